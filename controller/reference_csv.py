"""A pose reference from a CSV file, validated row by row (docs/model.md §0, §3; docs/interfaces.md §3).

Header ``time, x, y, alpha, theta_x, theta_y, z`` (SI, about home). Every refusal names
the file, the data row (and its line) and the column: an unknown, missing or repeated
column, a non-number, a time that does not increase, a time beyond the run's step limit,
a pose outside ±stroke/2 of its axis or one whose static leg voltages leave
V_min … V_max (§3). Bounded: :data:`CSV_MAX_LINE` characters a line,
:data:`CSV_MAX_ROWS` data rows (README "Limits and input checks").
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..plant_model.conventions import POSE_AXES
from ..plant_model.dynamics import StageDynamics
from ..plant_model.inputfiles import open_regular
from ..plant_model.parameters import StageParameters, load_parameters
from .references import Reference, ReferenceError, g_inverse

__all__ = ["CSV_COLUMNS", "CSV_MAX_LINE", "CSV_MAX_ROWS", "BOUND_RTOL", "validate", "load_reference_csv"]

CSV_COLUMNS: tuple[str, ...] = ("time",) + POSE_AXES
# Relative tolerance of the stroke/voltage checks (rounding at the exact extremes, E2).
BOUND_RTOL = 1e-9

# Bounds of a CSV reference file (README "Limits and input checks"): a line (or a quoted
# field) at most CSV_MAX_LINE characters — csv's own field limit; a reference row is
# seven numbers — and at most CSV_MAX_ROWS data rows (the table is held in memory).
CSV_MAX_LINE = 1024  # bytes, the line end excluded
CSV_MAX_FIELD = 64  # bytes of one field
CSV_MAX_ROWS = 1_000_000
CSV_MAX_LINES = 2 * CSV_MAX_ROWS  # lines of the file, blank ones too
CSV_MAX_TIME_S = 1.0e6  # the largest |time| of a row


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
    time after ``max_duration_s`` (the run's step limit × its step, docs/interfaces.md §1); a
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
    names = [h.strip(" \t") for h in header]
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
            text = row[c].strip(" \t")
            if _NUMBER.fullmatch(text) is None:
                raise ReferenceError(f"{where(r, CSV_COLUMNS[j])}: not a number: {row[c]!r}")
            v = float(text)
            if not math.isfinite(v):
                raise ReferenceError(f"{where(r, CSV_COLUMNS[j])}: not finite: {row[c]!r}")
            if j == 0 and not abs(v) <= CSV_MAX_TIME_S:
                limit = f"|time| <= {CSV_MAX_TIME_S:g} s"
                raise ReferenceError(f"{where(r, 'time')}: time {v!r} s lies beyond the longest reference, {limit}")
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


_CONTROL = re.compile(rb"[\x00-\x08\x0a-\x1f\x7f]")
_NUMBER = re.compile(
    r"[+-]?(?:(?i:inf|infinity|nan)|(?:{d}(?:\.(?:{d})?)?|\.{d})(?:[eE][+-]?{d})?)".format(d=r"[0-9](?:_?[0-9])*"),
    re.ASCII,
)
_BOM = b"\xef\xbb\xbf"


class _Reader:
    """The C reader's grammar (controller/c/s6d_csvref.c; docs/limits.md §4), line by line.

    Lines end at \\n, \\r\\n or a lone \\r; each at most CSV_MAX_LINE bytes; at most
    CSV_MAX_LINES lines, blank ones too; UTF-8 without control characters but tab; fields
    split at commas (a field starting with a quote runs to its closing quote, ``""`` a quote
    inside, on the same line), each at most CSV_MAX_FIELD bytes; a row whose fields hold only
    spaces and tabs is blank (skipped).
    """

    def __init__(self, origin: str) -> None:
        self.origin = origin
        self.names: list[str] | None = None
        self.rows = 0

    def fail(self, column: int | str, what: str) -> ReferenceError:
        row = self.rows + 1 if self.names is not None else 0
        if isinstance(column, int):
            column = repr(self.names[column]) if self.names is not None and column < len(self.names) else column + 1
        where = f"data row {row} (line {row + 1})" if row > 0 else "header row (line 1)"
        return ReferenceError(f"{self.origin}, {where}, column {column}: {what}")

    def split(self, raw: bytes) -> list[str] | None:
        """The fields of one line (None: a blank row)."""
        bad = _CONTROL.search(raw)
        if bad is not None:
            col = raw.count(b",", 0, bad.start())
            raise self.fail(col, f"control character (byte 0x{raw[bad.start()]:02x}): a CSV reference is UTF-8 text")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            col = raw.count(b",", 0, exc.start)
            raise self.fail(col, f"not UTF-8 (byte 0x{raw[exc.start]:02x}): a CSV reference is UTF-8 text") from None
        fields = text.split(",") if '"' not in text else self._quoted(text)
        for c, f in enumerate(fields):
            if len(f.encode("utf-8")) > CSV_MAX_FIELD:
                raise self.fail(c, f"field longer than {CSV_MAX_FIELD} bytes")
        if not raw or all(not f.strip(" \t") for f in fields):
            return None
        return fields

    def _quoted(self, text: str) -> list[str]:
        fields, cur, i, n = [], [], 0, len(text)
        quoted, at_start = False, True
        while i <= n:
            ch = text[i] if i < n else ","
            if i == n or (ch == "," and not quoted):
                if quoted:
                    raise self.fail(len(fields), "a quoted field runs past the end of its line")
                fields.append("".join(cur))
                cur, at_start = [], True
            elif ch == '"' and (at_start or quoted):
                if at_start:
                    quoted = True
                elif i + 1 < n and text[i + 1] == '"':
                    cur.append('"')
                    i += 1
                else:
                    quoted = False
                at_start = False
            else:
                at_start = False
                cur.append(ch)
            i += 1
        return fields


def _lines(fh: BinaryIO) -> Iterator[tuple[bytes, bool]]:
    """(line without its end, too long) for each line; a line over CSV_MAX_LINE bytes ends it."""
    data = fh.read(CSV_MAX_LINE + 2)
    if data.startswith(_BOM):
        data = data[3:]
    start = 0
    while True:
        m = _LINE_END.search(data, start)
        if m is None and len(data) - start > CSV_MAX_LINE:
            yield data[start : start + CSV_MAX_LINE + 1], True
            return
        if m is None or (m.group() == b"\r" and m.end() == len(data)):
            chunk = fh.read(1 << 16)
            if chunk:
                data, start = data[start:] + chunk, 0
                continue
            if m is None:
                if start < len(data):
                    yield data[start : start + CSV_MAX_LINE + 1], len(data) - start > CSV_MAX_LINE
                return
        j = m.start()
        if j - start > CSV_MAX_LINE:
            yield data[start : start + CSV_MAX_LINE], True
            return
        yield data[start:j], False
        start = m.end()


_LINE_END = re.compile(rb"\r\n|\r|\n")


def _read_rows(file: Path, origin: str) -> tuple[list[list[str]], list[int]]:
    """The non-blank CSV rows (header first) and the file line each is on; bounded (docs/limits.md §1, §2)."""
    rows: list[list[str]] = []
    lines: list[int] = []
    rd = _Reader(origin)
    try:
        with open_regular(file, "CSV reference", "reference", ReferenceError, "cannot read reference file: ") as fh:
            for n, (raw, too_long) in enumerate(_lines(fh), start=1):
                if n > CSV_MAX_LINES:
                    raise rd.fail("'time'", f"more than {CSV_MAX_LINES} lines (blank ones too)")
                if too_long:
                    raise rd.fail(raw.count(b","), f"line longer than {CSV_MAX_LINE} bytes")
                fields = rd.split(raw)
                if fields is None:
                    continue
                if rd.names is None:
                    rd.names = [f.strip(" \t") for f in fields]
                else:
                    rd.rows += 1
                    if rd.rows > CSV_MAX_ROWS:
                        raise ReferenceError(
                            f"{origin}, data row {rd.rows} (line {rd.rows + 1}), column 'time': more than "
                            f"{CSV_MAX_ROWS} data rows"
                        )
                rows.append(fields)
                lines.append(n)
    except OSError as exc:
        raise ReferenceError(f"{origin}: cannot read reference file: {exc.strerror or exc}") from None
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
