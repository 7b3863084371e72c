"""Results streamed to CSV in chunks (issue 4: a minute at 10 kHz keeps memory flat).

One column per recorded variable (``component.variable``), ``time`` first; values are
written with ``repr`` (shortest exact round trip), so a CSV read back is bit-identical.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import IO

import numpy as np

__all__ = ["CsvRecorder", "read_timeseries"]


class CsvRecorder:
    """Append rows; every ``chunk_rows`` rows (and on :meth:`close`) they go to disk.

    With ``path=None`` the rows stay in memory (tests, sweeps); ``rows()`` returns them.
    """

    def __init__(self, path: str | Path | None, columns: Sequence[str], chunk_rows: int = 4096) -> None:
        self.columns = ["time", *columns]
        self.path = Path(path) if path is not None else None
        self.chunk_rows = chunk_rows
        self._pending: list[list[float]] = []
        self._kept: list[list[float]] = []
        self.count = 0
        self._file: IO[str] | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", encoding="utf-8", newline="")
            self._file.write(",".join(self.columns) + "\n")
            self._file.flush()

    def append(self, row: list[float]) -> None:
        self._pending.append(row)
        self.count += 1
        if len(self._pending) >= self.chunk_rows:
            self.flush()

    def flush(self) -> None:
        if not self._pending:
            return
        if self._file is None:
            self._kept.extend(self._pending)
        else:
            self._file.write("".join(",".join(map(repr, r)) + "\n" for r in self._pending))
            self._file.flush()
        self._pending = []

    def close(self) -> None:
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None

    def rows(self) -> np.ndarray:
        """All rows so far as an array (memory mode), or read back from the file."""
        self.flush()
        if self.path is None:
            return np.array(self._kept, dtype=float).reshape(-1, len(self.columns))
        if self._file is not None:
            self._file.flush()
        return read_timeseries(self.path)[1]


def read_timeseries(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read a recorder CSV back: (columns, array of shape (rows, columns))."""
    p = Path(path)
    with p.open(encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    return header, data.reshape(-1, len(header))
