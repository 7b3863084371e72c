"""Recorded rows in preallocated numpy blocks, handed block by block to writers and scorers.

Off the hot path (docs/interfaces.md §6: every step by default, a minute at 10 kHz is
600 000 rows):

- A row is captured by copying the master's ctypes output buffers whole into the
  current block (one numpy row assignment per buffer from a zero-copy view of it, no
  Python object per row or value) and the time into a time column. :meth:`Recorder.append` takes a ready row instead.
- When a block of :data:`BLOCK_ROWS` rows is full it is assembled into the recorded
  column order (float64, Fortran order: each column contiguous) and handed to the
  sinks — file writers of :mod:`harness.timeseries`, the streaming scorer of
  :mod:`harness.scoring`, :class:`KeepRows` — in a writer thread, through a queue of at
  most :data:`QUEUE_BLOCKS` blocks: memory stays flat whatever the run's length, and the
  writers' bulk work (Arrow's CSV, IPC and Parquet writers, with the GIL released)
  overlaps the stepping.
- :meth:`Recorder.close` hands over the last, partial block and waits for the sinks.
  A sink's error (a full disk) is raised in the recording thread at the next block or
  at close.

A sink is any object with ``write(block)`` and ``close()``; ``block`` is an (n, columns)
float64 array, time first, that no one modifies afterwards.
"""

from __future__ import annotations

import ctypes
import queue
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from .timeseries import open_writer, read_timeseries

__all__ = ["BLOCK_ROWS", "QUEUE_BLOCKS", "BlockSink", "Source", "Recorder", "KeepRows", "read_timeseries"]

BLOCK_ROWS = 4096
QUEUE_BLOCKS = 2
_CTYPE_DTYPES = {ctypes.c_double: np.float64, ctypes.c_int: np.int32}


class BlockSink(Protocol):
    """What the recorder hands its blocks to (a file writer, a scorer, :class:`KeepRows`)."""

    def write(self, block: np.ndarray) -> None: ...

    def close(self) -> None: ...


class Source:
    """One buffer copied whole into each row: a ctypes array and where its entries go.

    ``columns`` pairs (index in the buffer, column index in the row, 1 … since 0 is time).
    """

    def __init__(self, buffer: ctypes.Array, columns: Sequence[tuple[int, int]]) -> None:
        self.buffer = buffer
        self.dtype = _CTYPE_DTYPES[buffer._type_]
        self.index = np.array([i for i, _ in columns], dtype=np.intp)
        self.columns = np.array([c for _, c in columns], dtype=np.intp)


class KeepRows:
    """A sink keeping every ``stride``-th row of some columns in memory (tests, sweeps, plots)."""

    def __init__(self, columns: Sequence[int] | None = None, stride: int = 1) -> None:
        self.columns = None if columns is None else np.asarray(columns, dtype=np.intp)
        self.stride = int(stride)
        self._blocks: list[np.ndarray] = []
        self._seen = 0

    def write(self, block: np.ndarray) -> None:
        first = (-self._seen) % self.stride
        rows = block[first :: self.stride]
        self._blocks.append(np.array(rows if self.columns is None else rows[:, self.columns]))
        self._seen += block.shape[0]

    def close(self) -> None:
        return None

    def array(self, ncols: int) -> np.ndarray:
        if not self._blocks:
            return np.empty((0, ncols if self.columns is None else self.columns.size))
        return np.concatenate(self._blocks)


class Recorder:
    """Rows of ``["time", *columns]`` in blocks; see the module docstring.

    ``path`` (optional) adds a file writer (format from ``fmt`` or the file name);
    ``keep=True`` keeps every row in memory (:meth:`rows`); ``sinks`` are more sinks.
    ``sources`` say how :meth:`capture` fills a row; without them rows come from
    :meth:`append`. ``threaded=False`` runs the sinks in the caller's thread.
    """

    def __init__(
        self,
        columns: Sequence[str],
        path: str | Path | None = None,
        fmt: str | None = None,
        sinks: Sequence[BlockSink] = (),
        keep: bool = False,
        sources: Sequence[Source] | None = None,
        block_rows: int = BLOCK_ROWS,
        threaded: bool = True,
    ) -> None:
        self.columns = ["time", *columns]
        self.path = Path(path) if path is not None else None
        self.block_rows = int(block_rows)
        self.count = 0
        self._kept = KeepRows() if keep else None
        self._sinks: list[BlockSink] = []
        if self.path is not None:
            self._sinks.append(open_writer(self.path, self.columns, fmt))
        self._sinks += list(sinks)
        if self._kept is not None:
            self._sinks.append(self._kept)
        self._sources = list(sources) if sources is not None else [self._row_source(len(columns))]
        self._times = np.empty(self.block_rows)
        self._raw = [np.empty((self.block_rows, len(s.buffer)), dtype=s.dtype) for s in self._sources]
        # (block, zero-copy numpy view of the buffer): a row is ``block[i] = view`` per source
        self._copies = [
            (raw, np.frombuffer(s.buffer, dtype=s.dtype)) for raw, s in zip(self._raw, self._sources, strict=True)
        ]
        self._i = 0
        self._error: BaseException | None = None
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        if threaded and self._sinks:
            self._queue = queue.Queue(maxsize=QUEUE_BLOCKS)
            self._thread = threading.Thread(target=self._drain, name="recorder", daemon=True)
            self._thread.start()

    def _row_source(self, n: int) -> Source:
        self._row_buffer = (ctypes.c_double * n)()
        return Source(self._row_buffer, [(j, j + 1) for j in range(n)])

    # --- the hot path ----------------------------------------------------------------
    def capture(self, t: float) -> None:
        """One row: the time and a copy of every source buffer as it is now."""
        i = self._i
        self._times[i] = t
        for raw, view in self._copies:
            raw[i] = view
        i += 1
        self._i = i
        if i == self.block_rows:
            self._emit()

    def slots(self) -> tuple[int, np.ndarray, list[tuple[np.ndarray, ctypes.Array]]]:
        """For a caller that writes rows itself (the master's C loop, :mod:`harness.cosim_c`):
        the next row's index in the current block, the time column, and each source's block
        (row-major, one row a copy of the whole buffer as :meth:`capture` makes it) with its buffer.
        The arrays stay the same for the recorder's life."""
        return self._i, self._times, [(raw, s.buffer) for raw, s in zip(self._raw, self._sources, strict=True)]

    def wrote(self, n: int) -> None:
        """``n`` rows were written into :meth:`slots` from the next row on; a full block is handed over."""
        i = self._i + int(n)
        if not 0 <= i <= self.block_rows:
            raise ValueError(f"wrote {n} rows from row {self._i} of a {self.block_rows}-row block")
        self._i = i
        if i == self.block_rows:
            self._emit()

    def append(self, row: Sequence[float]) -> None:
        """One ready row, time first (recorders made without ``sources``)."""
        self._row_buffer[:] = row[1:]
        self.capture(row[0])

    # --- blocks ----------------------------------------------------------------------
    def _assemble(self, n: int) -> np.ndarray:
        block = np.empty((n, len(self.columns)), order="F")
        block[:, 0] = self._times[:n]
        for raw, s in zip(self._raw, self._sources, strict=True):
            block[:, s.columns] = raw[:n, s.index]
        return block

    def _emit(self) -> None:
        n, self._i = self._i, 0
        self.count += n
        block = self._assemble(n)
        if self._error is not None:
            raise self._error
        if self._queue is not None:
            self._queue.put(block)
        else:
            for sink in self._sinks:
                sink.write(block)

    def _drain(self) -> None:
        q = self._queue
        while True:
            block = q.get()
            try:
                if block is None:
                    return
                if self._error is None:
                    for sink in self._sinks:
                        sink.write(block)
            except BaseException as exc:  # handed to the recording thread
                self._error = exc
            finally:
                q.task_done()

    def flush(self) -> None:
        """Hand over the rows captured so far (a partial block) and wait for the sinks."""
        if self._i:
            self._emit()
        if self._queue is not None:
            self._queue.join()
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Flush, stop the writer thread, close the sinks (files get their footers)."""
        try:
            self.flush()
        finally:
            if self._thread is not None:
                self._queue.put(None)
                self._thread.join()
                self._thread = None
            self._queue = None
            sinks, self._sinks = self._sinks, []
            for sink in sinks:
                sink.close()

    @property
    def active(self) -> bool:
        """Whether any sink takes the rows (else capturing them is pointless)."""
        return bool(self._sinks)

    @property
    def rows_recorded(self) -> int:
        return self.count + self._i

    def rows(self) -> np.ndarray:
        """Every row so far (memory mode), else the file read back."""
        self.flush()
        if self._kept is not None:
            return self._kept.array(len(self.columns))
        if self.path is None:
            raise ValueError("this recorder kept no rows and wrote no file")
        return read_timeseries(self.path)[1]
