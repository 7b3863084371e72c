"""Numeric CSV files of the identification workflow: excitations and recorded data sets.

A header row names the columns; every data row holds one finite number per column; time
is uniformly sampled. A bad file is refused with one line naming the file, the row (as
counted in the file, the header being row 1), the column and the value
(:class:`DataFileError`). UTF-8 (a BOM is accepted).
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

from .inputfiles import open_regular

__all__ = ["DataFileError", "MAX_ROWS", "read_numeric_csv", "uniform_step", "check_volts"]

MAX_ROWS = 2_000_000  # 200 s at 10 kHz; the table is held in memory
MAX_LINES = 2 * MAX_ROWS + 1  # lines of a file, blank ones too
MAX_LINE = 4096  # bytes of a line
CHUNK_ROWS = 65536  # rows parsed at a time
STEP_TOLERANCE = 1e-6  # relative spread of the time step a uniform record may have (printed times)


class DataFileError(ValueError):
    """A data file that cannot be used; the message names the file, the row and the column."""


def _open(path: Path) -> BinaryIO:
    """The file, if it is a regular file within the record size limit (plant_model/inputfiles.py)."""
    try:
        return open_regular(path, "data file", "record", DataFileError)
    except FileNotFoundError:
        raise DataFileError(f"{path}: does not exist") from None
    except OSError as exc:
        raise DataFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of every line, bounded: MAX_LINE bytes each, MAX_LINES lines (blank ones too)."""
    with _open(path) as fh:
        n = 0
        while raw := fh.readline(MAX_LINE + 3):
            n += 1
            if n > MAX_LINES:
                raise DataFileError(f"{path}: more than {MAX_LINES} lines (blank ones too)")
            if len(raw) > MAX_LINE + 2:
                raise DataFileError(f"{path}: row {n}: longer than {MAX_LINE} bytes")
            try:
                text = raw.decode("utf-8-sig" if n == 1 else "utf-8")
            except UnicodeDecodeError as exc:
                raise DataFileError(f"{path}: line {n}: not UTF-8 text (byte 0x{raw[exc.start]:02x})") from None
            yield n, text


def _header(path: Path, names: list[str], required: Sequence[str], optional: Sequence[str]) -> list[str]:
    allowed = list(required) + list(optional)
    for name in names:
        if name not in allowed:
            hint = difflib.get_close_matches(name, allowed, n=1)
            did = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise DataFileError(f"{path}: row 1: unknown column {name!r}{did}; expected {', '.join(required)}")
        if names.count(name) > 1:
            raise DataFileError(f"{path}: row 1: column {name!r} given twice")
    missing = [n for n in required if n not in names]
    if missing:
        raise DataFileError(f"{path}: row 1: missing column(s) {', '.join(missing)} (header: {', '.join(names)})")
    return names


def _bad_cell(path: Path, rows: list[list[str]], names: list[str]) -> DataFileError:
    """The first cell that is not a finite number, named (the slow path, for the message)."""
    for r, row in enumerate(rows, start=2):
        if len(row) != len(names):
            return DataFileError(f"{path}: row {r}: {len(row)} values, the header names {len(names)} columns")
        for name, cell in zip(names, row, strict=True):
            try:
                x = float(cell)
            except ValueError:
                return DataFileError(f"{path}: row {r}, column {name!r}: {cell.strip()!r} is not a number")
            if not math.isfinite(x):
                return DataFileError(f"{path}: row {r}, column {name!r}: {cell.strip()!r} is not a finite number")
    return DataFileError(f"{path}: unreadable numbers")  # pragma: no cover - the fast path found a problem


def _parse(path: Path, body: list[str], names: list[str], first_row: int) -> np.ndarray:
    """A chunk of data rows as floats (rows × columns); the first bad cell named."""
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
        ok = data.shape[1] == len(names) and np.isfinite(data).all()
    except ValueError:
        ok = False
    if not ok:
        err = _bad_cell(path, list(csv.reader(body)), names)
        raise DataFileError(_renumber(str(err), first_row))
    return data


def _renumber(message: str, first_row: int) -> str:
    """_bad_cell counts rows from 2 (a chunk's first); the file's row numbers instead."""
    m = re.search(r": row (\d+)", message)
    if m is None:
        return message
    row = int(m.group(1)) - 2 + first_row
    return message[: m.start(1)] + str(row) + message[m.end(1) :]


def read_numeric_csv(
    path: str | Path, required: Sequence[str], optional: Sequence[str] = ()
) -> tuple[list[str], np.ndarray]:
    """(column names as in the file, rows × columns float array); refused naming the problem.

    Bounded (docs/limits.md §1, §2): a regular file of at most ``MAX_BYTES["record"]``
    bytes, lines of at most :data:`MAX_LINE` bytes, at most :data:`MAX_LINES` lines and
    :data:`MAX_ROWS` data rows; the table's memory is planned from the header and the
    file's size (a row of n columns takes at least 2n bytes) before the rows are read.
    """
    p = Path(path)
    lines = _lines(p)
    first = next(lines, None)
    if first is None or not first[1].strip():
        raise DataFileError(f"{p}: empty file (expected a header row: {', '.join(required)})")
    names = _header(p, [c.strip() for c in next(csv.reader([first[1]]))], required, optional)
    rows = min(MAX_ROWS, os.stat(p).st_size // (2 * len(names)) + 1)
    table = np.empty((rows, len(names)))
    n, chunk, chunk_row = 0, [], 2
    for number, line in lines:
        if not line.strip():
            continue
        if n + len(chunk) >= MAX_ROWS:
            raise DataFileError(f"{p}: more than {MAX_ROWS} data rows (the limit)")
        if not chunk:
            chunk_row = number
        chunk.append(line.rstrip("\r\n"))
        if len(chunk) == CHUNK_ROWS:
            n = _store(table, n, _parse(p, chunk, names, chunk_row))
            chunk = []
    if chunk:
        n = _store(table, n, _parse(p, chunk, names, chunk_row))
    if n == 0:
        raise DataFileError(f"{p}: no data rows under the header")
    return names, table[:n].copy() if n < rows // 2 else table[:n]


def _store(table: np.ndarray, n: int, data: np.ndarray) -> int:
    if n + data.shape[0] > table.shape[0]:  # pragma: no cover - the plan is an upper bound
        raise DataFileError("the data rows exceed the table planned from the file's size")
    table[n : n + data.shape[0]] = data
    return n + data.shape[0]


def uniform_step(path: str | Path, times: np.ndarray) -> float:
    """The record's sample time (its span over its steps); refused naming the row where time does not
    advance uniformly."""
    if times.size < 2:
        raise DataFileError(f"{path}: one data row: a record needs at least two samples")
    dt = np.diff(times)
    h = float(times[-1] - times[0]) / (times.size - 1)
    bad = np.flatnonzero(~(np.abs(dt - h) <= STEP_TOLERANCE * h)) if h > 0 else np.array([0])
    if bad.size:
        r = int(bad[0])
        raise DataFileError(
            f"{path}: row {r + 3}, column 'time': {times[r + 1]!r} s after {times[r]!r} s; the rows must be "
            f"uniformly sampled (the record's step is {h!r} s)"
        )
    return h


def check_volts(path: str | Path, names: Sequence[str], volts: np.ndarray, v_min: float, v_max: float) -> None:
    """Every voltage inside the amplifier's range V_min … V_max (docs/limits.md §3); refused naming
    the row (the header being row 1) and the column."""
    bad = np.argwhere(~((volts >= v_min) & (volts <= v_max)))
    if bad.size:
        r, c = (int(x) for x in bad[0])
        raise DataFileError(
            f"{path}: row {r + 2}, {names[c]} = {float(volts[r, c])!r} V lies outside the amplifier's range "
            f"{v_min:g} … {v_max:g} V"
        )
