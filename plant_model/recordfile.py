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
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["DataFileError", "MAX_ROWS", "read_numeric_csv", "uniform_step"]

MAX_ROWS = 2_000_000  # 200 s at 10 kHz; the table is held in memory
STEP_TOLERANCE = 1e-6  # relative spread of the time step a uniform record may have (printed times)


class DataFileError(ValueError):
    """A data file that cannot be used; the message names the file, the row and the column."""


def _text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise DataFileError(f"{path}: is a folder, not a file") from None
    except FileNotFoundError:
        raise DataFileError(f"{path}: does not exist") from None
    except OSError as exc:
        raise DataFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise DataFileError(f"{path}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x})") from None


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


def read_numeric_csv(
    path: str | Path, required: Sequence[str], optional: Sequence[str] = ()
) -> tuple[list[str], np.ndarray]:
    """(column names as in the file, rows × columns float array); refused naming the problem."""
    p = Path(path)
    text = _text(p)
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise DataFileError(f"{p}: empty file (expected a header row: {', '.join(required)})")
    names = _header(p, [c.strip() for c in next(csv.reader([lines[0]]))], required, optional)
    body = [line for line in lines[1:] if line.strip()]
    if not body:
        raise DataFileError(f"{p}: no data rows under the header")
    if len(body) > MAX_ROWS:
        raise DataFileError(f"{p}: {len(body)} data rows, more than the limit of {MAX_ROWS}")
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
        ok = data.shape[1] == len(names) and np.isfinite(data).all()
    except ValueError:
        ok = False
    if not ok:
        raise _bad_cell(p, list(csv.reader(body)), names)
    return names, data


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
