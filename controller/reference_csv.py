"""A pose reference from a CSV file, validated row by row (spec MODEL.md §0, §3; INTERFACES.md §3).

Header ``time, x, y, alpha, theta_x, theta_y, z`` (SI, about home). Every refusal names
the file, the data row (and its line) and the column: an unknown, missing or repeated
column, a non-number, a time that does not increase, a time beyond the run's step limit,
a pose outside ±stroke/2 of its axis or one whose static leg voltages leave
V_min … V_max (§3). Bounded: :data:`CSV_MAX_LINE` characters a line,
:data:`CSV_MAX_ROWS` data rows (README "Limits and input checks").
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..plant_model.conventions import POSE_AXES
from ..plant_model.dynamics import StageDynamics
from ..plant_model.parameters import StageParameters, load_parameters
from .references import Reference, ReferenceError, g_inverse

__all__ = ["CSV_COLUMNS", "CSV_MAX_LINE", "CSV_MAX_ROWS", "BOUND_RTOL", "validate", "load_reference_csv"]

CSV_COLUMNS: tuple[str, ...] = ("time",) + POSE_AXES
# Relative tolerance of the stroke/voltage checks (rounding at the exact extremes, E2).
BOUND_RTOL = 1e-9

# Bounds of a CSV reference file (README "Limits and input checks"): a line (or a quoted
# field) at most CSV_MAX_LINE characters — csv's own field limit; a reference row is
# seven numbers — and at most CSV_MAX_ROWS data rows (the table is held in memory).
CSV_MAX_LINE = 131072
CSV_MAX_ROWS = 1_000_000


def _where(origin: str, row: int | None, column: str | None, lines: list[int] | None = None) -> str:
    parts = [origin]
    if row is not None:
        line = lines[row] if lines is not None and row < len(lines) else row + 1
        parts.append(f"data row {row} (line {line})")
    if column is not None:
        parts.append(f"column {column!r}")
    return ", ".join(parts)


def validate(
    header: list[str],
    rows: list[list[str]],
    params: StageParameters,
    origin: str = "<reference>",
    *,
    max_duration_s: float | None = None,
    lines: list[int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Check a parsed CSV table; returns (times (N,), poses (N, 6)) or raises ReferenceError.

    Refused, naming the data row (1-based) and column: a missing, unknown or repeated
    column; a non-number, NaN or inf; a time not strictly after the previous row's; a
    time after ``max_duration_s`` (the run's step limit × its step, INTERFACES.md §1); a
    pose outside ±stroke/2 of its own axis (§3); a pose whose static leg voltages
    (V_b + G⁻¹ q) leave V_min … V_max; and a file without data rows. ``lines[r]`` is the
    file line of data row r (row 0: the header) when the caller knows it.
    """

    def where(row: int | None, column: str | None) -> str:
        return _where(origin, row, column, lines)

    names = _check_header(header, origin)
    if not rows:
        raise ReferenceError(f"{where(1, 'time')}: the file has no data rows")
    times, poses = _parse_table(names, rows, where)
    bad = np.nonzero(np.diff(times) <= 0)[0]
    if bad.size:
        r = int(bad[0]) + 2
        t, before = float(times[r - 1]), float(times[r - 2])
        what = "duplicate time" if t == before else "time goes backwards"
        raise ReferenceError(f"{where(r, 'time')}: {what}: {t!r} after {before!r} (must increase strictly)")
    if max_duration_s is not None and times[-1] > max_duration_s * (1 + 1e-9):  # rounding of steps × step
        r = int(np.argmax(times > max_duration_s * (1 + 1e-9))) + 1
        raise ReferenceError(
            f"{where(r, 'time')}: {float(times[r - 1])!r} s is beyond the longest run allowed, {max_duration_s:.6g} s "
            "(the step limit × the step); raise the limit with --max-steps N (max_steps = N in a system or "
            "sweep file)"
        )
    _check_bounds(poses, params, where)
    return times, poses


def _check_header(header: list[str], origin: str) -> list[str]:
    names = [h.strip() for h in header]
    for c, name in enumerate(names):
        if name not in CSV_COLUMNS:
            raise ReferenceError(
                f"{_where(origin, None, name)}: unknown column in header (column {c + 1}); expected {CSV_COLUMNS}"
            )
        if names.count(name) > 1:
            raise ReferenceError(f"{_where(origin, None, name)}: column given twice in header")
    for name in CSV_COLUMNS:
        if name not in names:
            raise ReferenceError(f"{_where(origin, None, name)}: missing column (header has {names})")
    return names


def _parse_table(
    names: list[str], rows: list[list[str]], where: Callable[[int | None, str | None], str]
) -> tuple[np.ndarray, np.ndarray]:
    order = [names.index(c) for c in CSV_COLUMNS]
    table = np.empty((len(rows), 7))
    for r, row in enumerate(rows, start=1):
        if len(row) != len(names):
            col = names[min(len(row), len(names) - 1)]
            raise ReferenceError(f"{where(r, col)}: row has {len(row)} fields, header has {len(names)}")
        for j, c in enumerate(order):
            try:
                v = float(row[c])
            except ValueError:
                raise ReferenceError(f"{where(r, CSV_COLUMNS[j])}: not a number: {row[c][:40]!r}") from None
            if not math.isfinite(v):
                raise ReferenceError(f"{where(r, CSV_COLUMNS[j])}: not finite: {row[c]!r}")
            table[r - 1, j] = v
    return table[:, 0].copy(), table[:, 1:].copy()


def _check_bounds(poses: np.ndarray, params: StageParameters, where: Callable[[int | None, str | None], str]) -> None:
    """Each pose inside ±stroke/2 of its axis, and its static leg voltages inside V_min … V_max (§3)."""
    half = StageDynamics(params).strokes() / 2
    over = np.abs(poses) > half * (1 + BOUND_RTOL)
    if over.any():
        r, j = (int(x) for x in np.argwhere(over)[0])
        raise ReferenceError(
            f"{where(r + 1, POSE_AXES[j])}: {float(poses[r, j])!r} is outside the stroke "
            f"±{float(half[j])!r} about home (§3)"
        )
    Ginv = g_inverse(params)
    a = params.actuator
    volts = a.V_bias + poses @ Ginv.T
    tol = BOUND_RTOL * (a.V_max - a.V_min)
    out = (volts < a.V_min - tol) | (volts > a.V_max + tol)
    if out.any():
        r, leg = (int(x) for x in np.argwhere(out)[0])
        j = int(np.argmax(np.abs(Ginv[leg] * poses[r])))
        raise ReferenceError(
            f"{where(r + 1, POSE_AXES[j])}: the pose needs {volts[r, leg]:.3f} V on leg d{leg + 1}, outside "
            f"{a.V_min} … {a.V_max} V (static inverse, §3; largest share from {POSE_AXES[j]!r})"
        )


_LINE_END = re.compile(rb"[\r\n]")


def _raw_lines(fh: BinaryIO, limit: int) -> Iterator[bytes]:
    """The file's lines with their ends (\\n, \\r\\n or a lone \\r); a line over ``limit`` bytes ends it."""
    pending = b""
    while True:
        chunk = fh.read(1 << 16)
        data, start = pending + chunk, 0
        while (m := _LINE_END.search(data, start)) is not None:
            j = m.start()
            if data[j] == 13 and j + 1 == len(data) and chunk:
                break  # a \r at the end of what was read: a \n may follow
            end = j + 2 if data[j : j + 2] == b"\r\n" else j + 1
            yield data[start:end]
            start = end
        pending = data[start:]
        if len(pending) > limit or not chunk:
            if pending:
                yield pending
            return


def _decoded_lines(fh: BinaryIO, origin: str) -> Iterator[str]:
    """The file's lines as UTF-8 text (a BOM dropped), each at most CSV_MAX_LINE bytes long."""
    for n, raw in enumerate(_raw_lines(fh, CSV_MAX_LINE), start=1):
        if len(raw) > CSV_MAX_LINE:
            raise ReferenceError(
                f"{origin}, line {n}: longer than {CSV_MAX_LINE} characters (a reference row is 7 numbers)"
            )
        try:
            yield raw.decode("utf-8-sig" if n == 1 else "utf-8")
        except UnicodeDecodeError as exc:
            byte = raw[exc.start : exc.start + 1].hex()
            raise ReferenceError(
                f"{origin}, line {n}: not UTF-8 text (byte 0x{byte} at character {exc.start + 1}); "
                "save the file as UTF-8"
            ) from None


def _read_rows(file: Path, origin: str) -> tuple[list[list[str]], list[int]]:
    """The non-blank CSV rows (header first) and the file line each ends on; bounded (CSV_MAX_*)."""
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        with file.open("rb") as fh:
            reader = csv.reader(_decoded_lines(fh, origin))
            try:
                for row in reader:
                    if row and any(cell.strip() for cell in row):
                        rows.append(row)
                        lines.append(reader.line_num)
                        if len(rows) > CSV_MAX_ROWS + 1:
                            raise ReferenceError(
                                f"{origin}, line {reader.line_num}: more than {CSV_MAX_ROWS} data rows "
                                "(the limit of a CSV reference; sample it more coarsely, it is interpolated)"
                            )
            except csv.Error as exc:
                raise ReferenceError(f"{origin}, line {reader.line_num}: not a readable CSV row ({exc})") from None
    except IsADirectoryError:
        raise ReferenceError(f"{origin}: cannot read reference file: it is a folder") from None
    except OSError as exc:
        raise ReferenceError(f"{origin}: cannot read reference file: {exc.strerror or exc}") from exc
    return rows, lines


def load_reference_csv(
    path: str | Path, params: StageParameters | None = None, *, max_duration_s: float | None = None
) -> Reference:
    """A reference from a CSV file: header ``time, x, y, alpha, theta_x, theta_y, z`` (SI).

    UTF-8 text (a BOM is accepted); a line at most :data:`CSV_MAX_LINE` characters, at
    most :data:`CSV_MAX_ROWS` data rows, a last time at most ``max_duration_s`` (None: no
    bound; the harness passes its step limit × the step). Linear interpolation between
    rows; the first row holds before its time, the last row after its time. The natural
    duration is the last row's time; there is no period (``period_s`` None: the error
    window starts at 0 unless the caller gives one).
    """
    p = params if params is not None else load_parameters()
    file = Path(path)
    origin = str(file)
    rows, lines = _read_rows(file, origin)
    if not rows:
        raise ReferenceError(f"{_where(origin, 1, 'time')}: empty file (no header, no data rows)")
    times, poses = validate(rows[0], rows[1:], p, origin, max_duration_s=max_duration_s, lines=lines)
    moving = tuple(j for j in range(6) if np.ptp(poses[:, j]) > 0)

    def f(t: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t, times, poses[:, j]) for j in range(6)])

    return Reference(f"CSV {file.name}", float(times[-1]), None, moving, f, "tracking", 0)
