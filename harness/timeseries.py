"""The recorded time series on disk: CSV, Arrow IPC stream or Parquet, written a block at a time.

One column per recorded variable (``component.variable``), ``time`` first, float64 (the
Integer and Boolean outputs too). A writer takes whole blocks of rows (the recorder's,
:mod:`harness.recorder`) and writes each in one bulk call:

- ``csv`` → ``timeseries.csv``: header row, then every double as its shortest round-trip
  digits, written by Arrow's CSV writer (the pinned pyarrow; ``50``, ``1e-7``, ``-0``,
  ``5e-324``, ``nan``, ``inf``), so a file read back is bit-identical (every double,
  subnormals, ±0 and the extremes included: tests/test_recorder.py).
- ``arrow`` → ``timeseries.arrows``: the Arrow IPC *stream* format (one record batch per
  block; ``pyarrow.ipc.open_stream``). A stream needs no footer.
- ``parquet`` → ``timeseries.parquet``: one row group per block, its footer written at
  the end. Until then ``timeseries.partial.arrows`` (an IPC stream of the same blocks)
  is kept beside it as the readable fallback and removed once the Parquet file is closed.

Every block goes to the operating system when it is written (unbuffered file handles),
so a process killed with SIGKILL leaves a file that :func:`read_timeseries` reads up to
its last complete block: a truncated last CSV line or IPC message is dropped, and a
Parquet file without its footer is read from its fallback stream.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.ipc as paipc
import pyarrow.parquet as pq

__all__ = [
    "FORMATS",
    "timeseries_path",
    "format_of",
    "open_writer",
    "CsvWriter",
    "ArrowStreamWriter",
    "ParquetBlockWriter",
    "iter_blocks",
    "read_timeseries",
]

FORMATS: dict[str, str] = {"csv": "timeseries.csv", "arrow": "timeseries.arrows", "parquet": "timeseries.parquet"}
PARQUET_FALLBACK = "timeseries.partial.arrows"
_TAIL = 1 << 16  # bytes read from a CSV's end to find its last complete line


def timeseries_path(out_dir: str | Path, fmt: str = "csv") -> Path:
    """``out_dir/timeseries.<ext>`` for ``fmt`` in :data:`FORMATS`."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown time-series format {fmt!r} (one of {', '.join(FORMATS)})")
    return Path(out_dir) / FORMATS[fmt]


def format_of(path: str | Path) -> str:
    """The format of a time-series file, from its name."""
    name = Path(path).name
    if name.endswith(".csv"):
        return "csv"
    if name.endswith(".arrows") or name.endswith(".arrow"):
        return "arrow"
    if name.endswith(".parquet"):
        return "parquet"
    raise ValueError(f"{path}: not a time-series file (.csv, .arrows or .parquet)")


def _schema(columns: Sequence[str]) -> pa.Schema:
    return pa.schema([(c, pa.float64()) for c in columns])


def _batch(block: np.ndarray, schema: pa.Schema) -> pa.RecordBatch:
    """A record batch over the block's columns (zero-copy for a Fortran-ordered block)."""
    return pa.RecordBatch.from_arrays([pa.array(block[:, j]) for j in range(block.shape[1])], schema=schema)


class CsvWriter:
    """``timeseries.csv``: the header at open, then one bulk write per block (Arrow's CSV
    writer: shortest round-trip digits, the GIL released while it formats)."""

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.schema = _schema(columns)
        self._sink = pa.OSFile(str(self.path), "wb")
        self._sink.write((",".join(columns) + "\n").encode())
        self._options = pacsv.WriteOptions(include_header=False, quoting_style="none", batch_size=1 << 16)

    def write(self, block: np.ndarray) -> None:
        pacsv.write_csv(_batch(block, self.schema), self._sink, self._options)

    def close(self) -> None:
        self._sink.close()


class ArrowStreamWriter:
    """``timeseries.arrows``: one IPC record batch per block."""

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.schema = _schema(columns)
        self._sink = pa.OSFile(str(self.path), "wb")
        self._writer = paipc.new_stream(self._sink, self.schema)

    def write(self, block: np.ndarray) -> None:
        self.write_batch(_batch(block, self.schema))

    def write_batch(self, batch: pa.RecordBatch) -> None:
        self._writer.write_batch(batch)

    def close(self) -> None:
        self._writer.close()
        self._sink.close()


class ParquetBlockWriter:
    """``timeseries.parquet`` (a row group per block) with its IPC-stream fallback until closed."""

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.fallback = self.path.with_name(PARQUET_FALLBACK)
        self.schema = _schema(columns)
        self._stream = ArrowStreamWriter(self.fallback, columns)
        self._writer = pq.ParquetWriter(str(self.path), self.schema)

    def write(self, block: np.ndarray) -> None:
        batch = _batch(block, self.schema)
        self._stream.write_batch(batch)
        self._writer.write_batch(batch, row_group_size=batch.num_rows)

    def close(self) -> None:
        self._writer.close()
        self._stream.close()
        self.fallback.unlink(missing_ok=True)


_WRITERS = {"csv": CsvWriter, "arrow": ArrowStreamWriter, "parquet": ParquetBlockWriter}


def open_writer(path: str | Path, columns: Sequence[str], fmt: str | None = None):
    """A block writer for ``path`` (format from ``fmt`` or the file name)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return _WRITERS[fmt or format_of(p)](p, columns)


# --- reading ---------------------------------------------------------------------------
def _complete_csv(path: Path) -> Any:
    """The file as an Arrow input, up to its last newline (a killed writer's partial line dropped).

    A file that ends with a newline is streamed from disk (flat memory); only a torn one
    is memory-mapped to cut its last line.
    """
    with path.open("rb") as f:
        f.seek(0, 2)
        if f.tell() == 0:
            return pa.BufferReader(b"")
        f.seek(-1, 2)
        if f.read(1) == b"\n":
            return pa.OSFile(str(path))
    buf = pa.memory_map(str(path)).read_buffer()
    end = buf.size
    while end > 0:
        start = max(0, end - _TAIL)
        nl = buf.slice(start, end - start).to_pybytes().rfind(b"\n")
        if nl >= 0:
            return pa.BufferReader(buf.slice(0, start + nl + 1))
        end = start
    return pa.BufferReader(b"")


def _csv_blocks(path: Path) -> Iterator[tuple[list[str], np.ndarray]]:
    with path.open(encoding="utf-8") as f:
        header = f.readline()
    if not header.endswith("\n"):
        return
    columns = header.strip().split(",")
    data = _complete_csv(path)
    convert = pacsv.ConvertOptions(
        column_types={c: pa.float64() for c in columns}, null_values=[], strings_can_be_null=False
    )
    read = pacsv.ReadOptions(column_names=columns, skip_rows=1, block_size=1 << 24)
    with data:
        reader = pacsv.open_csv(data, read_options=read, convert_options=convert)
        for batch in reader:
            yield columns, _to_numpy(batch)


def _stream_blocks(path: Path) -> Iterator[tuple[list[str], np.ndarray]]:
    """Batches of an IPC stream up to the first incomplete one (a killed writer's tail)."""
    with pa.OSFile(str(path)) as source:
        try:
            reader = paipc.open_stream(source)
        except (pa.ArrowInvalid, OSError):
            return  # not even the schema: nothing was recorded
        columns = reader.schema.names
        while True:
            try:
                batch = reader.read_next_batch()
            except (StopIteration, pa.ArrowInvalid, OSError):
                return  # the end, or a killed writer's torn last message
            yield columns, _to_numpy(batch)


def _parquet_blocks(path: Path) -> Iterator[tuple[list[str], np.ndarray]]:
    fallback = path.with_name(PARQUET_FALLBACK)
    try:
        pf = pq.ParquetFile(str(path))
    except (pa.ArrowInvalid, OSError):
        if fallback.exists():  # no footer yet (the run was killed): read the stream beside it
            yield from _stream_blocks(fallback)
            return
        raise
    for i in range(pf.num_row_groups):
        batch = pf.read_row_group(i)
        yield batch.schema.names, _to_numpy(batch)


def _to_numpy(batch: pa.RecordBatch | pa.Table) -> np.ndarray:
    out = np.empty((batch.num_rows, batch.num_columns), order="F")
    for j in range(batch.num_columns):
        out[:, j] = batch.column(j).to_numpy()
    return out


def iter_blocks(path: str | Path) -> Iterator[tuple[list[str], np.ndarray]]:
    """``(columns, block)`` for each stored block of a time-series file, in order (flat memory)."""
    p = Path(path)
    readers = {"csv": _csv_blocks, "arrow": _stream_blocks, "parquet": _parquet_blocks}
    yield from readers[format_of(p)](p)


def read_timeseries(path: str | Path) -> tuple[list[str], np.ndarray]:
    """A time-series file read back: (columns, array of shape (rows, columns))."""
    p = Path(path)
    columns: list[str] | None = None
    parts = []
    for cols, block in iter_blocks(p):
        columns = cols
        parts.append(block)
    if columns is None:
        columns = _header_only(p)
    if not parts:
        return columns, np.empty((0, len(columns)))
    return columns, np.concatenate(parts)


def _header_only(path: Path) -> list[str]:
    """The columns of a file that holds no rows yet."""
    fmt = format_of(path)
    if fmt == "csv":
        with path.open(encoding="utf-8") as f:
            return f.readline().strip().split(",")
    target = path.with_name(PARQUET_FALLBACK) if fmt == "parquet" and not _has_footer(path) else path
    try:
        if fmt == "parquet" and target == path:
            return pq.ParquetFile(str(path)).schema_arrow.names
        with pa.OSFile(str(target)) as source:
            return paipc.open_stream(source).schema.names
    except (pa.ArrowInvalid, OSError):
        return []


def _has_footer(path: Path) -> bool:
    try:
        pq.ParquetFile(str(path))
    except (pa.ArrowInvalid, OSError):
        return False
    return True
