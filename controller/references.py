"""Reference poses shared by the direct loop, the Trajectory FMU and the harness.

Spec MODEL.md §0 (pose order, every reference centred on home), §3 (strokes), §6
(experiments E1 … E10); INTERFACES.md §2 (lead), §3 (SI in CSV files).

- :func:`scenario_reference` builds E1 … E10 from the ``[experiments]`` entries of the
  parameter file. Every formula starts at t = 0 where the paper's starts; the paper's
  sensor-zero centres are subtracted (e.g. E5 ``x = R cos 2πft, y = R sin 2πft``, so the
  first period holds an R jump in x, which the error window excludes).
- E1 (steps): for each of X, Y, Z in turn a segment of ``e1_axis_s``; the axis steps by
  ``e1_step`` at ``e1_step_time_s`` into its segment and returns to 0 at the segment's
  end, so every segment starts from home (the return's transient is the next segment's
  first ``e1_step_time_s``).
- E2 (strokes, open loop): per DOF a hold of ``e2_hold_s`` at the + extreme voltages of
  §3 (:func:`stroke_voltages`), then one at the − extreme; the reference pose is the
  linear static pose ±stroke/2, the leg voltages are :attr:`Reference.volts`.
- E3 (staircase): per axis (pose order) one hold at 0, then ``e3_count`` steps of
  ``e3_steps[axis]``, each held ``e3_hold_s``; the axis returns to 0 when the next axis'
  segment starts (its level-0 hold).
- E6: the six single-axis sines in pose order, each ``e6_axis_s`` long, each starting at
  0 (``A sin 2πf(t − t_i)``) and back at 0 after its segment; scored per segment.
- E9: regular pentagon in XZ, first vertex at (x, z) = (R, 0), counter-clockwise
  (x towards z), constant speed along the edges, one lap per ``e9_lap_s``.
- Periodic references (E4 … E10 except E10's fixed 7.5 s) run ``tracking_periods``
  periods; E10's z ramp holds after ``e10_duration_s``.
- A reference that starts away from the stage (a CSV file whose first pose is not home):
  :func:`start_offsets` measures the offset against 3σ of the sensor noise (MODEL.md §4);
  :func:`ramp_in` blends it in from home over S seconds with the quintic smoothstep
  :func:`smoothstep5` — the one implementation the Trajectory FMU (``ramp_in_s``) and
  the direct loop share.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..plant_model.dynamics import StageDynamics
from ..plant_model.parameters import StageParameters, load_parameters

__all__ = [
    "AXES",
    "ReferenceError",
    "StepEvent",
    "StairStep",
    "AxisSegment",
    "Reference",
    "LeadingReference",
    "scenario_reference",
    "scenario_number",
    "stroke_voltages",
    "static_leg_voltages",
    "load_reference_csv",
    "validate",
    "smoothstep5",
    "ramp_in",
    "start_offsets",
    "START_OFFSET_SIGMAS",
]

AXES: tuple[str, ...] = ("x", "y", "alpha", "theta_x", "theta_y", "z")
CSV_COLUMNS: tuple[str, ...] = ("time",) + AXES
_IX = {a: i for i, a in enumerate(AXES)}
# E1 steps X, then Y, then Z (spec §6 table: "steps X, Y, Z").
E1_AXES: tuple[int, ...] = (_IX["x"], _IX["y"], _IX["z"])
# Relative tolerance of the stroke/voltage checks (rounding at the exact extremes, E2).
_BOUND_RTOL = 1e-9
# A reference's first pose this many sensor-noise σ (MODEL.md §4) away from the stage's
# initial pose (home) on an axis "starts away from the stage" (the harness warns).
START_OFFSET_SIGMAS = 3.0


class ReferenceError(ValueError):  # the project's name (shadows the weakref builtin)
    """A reference (CSV file or scenario) is unusable; the message names row and column."""


@dataclass(frozen=True)
class StepEvent:
    """E1: ``axis`` steps by ``size`` at ``time_s``; scored until ``end_s``."""

    axis: int
    time_s: float
    size: float
    end_s: float


@dataclass(frozen=True)
class StairStep:
    """E3: level ``index`` (0 = the base hold) of ``axis`` over [t_start, t_end)."""

    axis: int
    index: int
    t_start: float
    t_end: float
    level: float


@dataclass(frozen=True)
class AxisSegment:
    """The part [t_start, t_end) of the run that belongs to ``axis`` (E2, E6)."""

    axis: int
    t_start: float
    t_end: float


PoseFunction = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, eq=False)
class Reference:
    """A pose reference r(t) (SI, pose order, about home).

    ``kind`` is how :mod:`harness.metrics` scores it: ``tracking`` (window after the
    first period), ``segments`` (E6: each axis in its own segment), ``steps`` (E1),
    ``strokes`` (E2), ``staircase`` (E3). The scoring constants of spec §6 travel with
    the reference (``settle_band`` = e1_settle_band, ``stair_window_s`` = e3_window_s,
    ``stair_sigma_factor`` = e3_sigma_factor) so the metrics need no parameter set.
    """

    name: str
    duration_s: float
    period_s: float | None
    moving_axes: tuple[int, ...]
    function: PoseFunction = field(repr=False)
    kind: str = "tracking"
    scenario: int = 0
    steps: tuple[StepEvent, ...] = ()
    staircase: tuple[StairStep, ...] = ()
    segments: tuple[AxisSegment, ...] = ()
    volts: PoseFunction | None = field(default=None, repr=False)
    strokes: tuple[float, ...] | None = None
    settle_band: float | None = None
    settle_guard_s: float = 0.0
    stair_window_s: float | None = None
    stair_sigma_factor: float | None = None

    def sample(self, times: np.ndarray) -> np.ndarray:
        """r at every time of ``times`` (vectorised), shape (N, 6)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        out = np.asarray(self.function(t), dtype=float)
        return out.reshape(t.size, 6)

    def __call__(self, t: float) -> np.ndarray:
        """r(t), shape (6,)."""
        return self.sample(np.array([float(t)]))[0]

    def sample_volts(self, times: np.ndarray) -> np.ndarray:
        """E2's open-loop leg voltages at ``times``, shape (N, 6)."""
        if self.volts is None:
            raise ReferenceError(f"reference {self.name!r} has no open-loop voltage schedule")
        t = np.asarray(times, dtype=float).reshape(-1)
        return np.asarray(self.volts(t), dtype=float).reshape(t.size, 6)


class LeadingReference:
    """The Trajectory with lead L: at step k it outputs r(t_k + L·Ts) (INTERFACES §2).

    Times are (k + L)·Ts from the integer step (no accumulated drift).
    """

    def __init__(self, reference: Reference, lead_samples: int, step_s: float) -> None:
        if lead_samples < 0 or int(lead_samples) != lead_samples:
            raise ValueError(f"lead_samples must be a non-negative integer, got {lead_samples!r}")
        if not step_s > 0:
            raise ValueError(f"step_s must be > 0, got {step_s!r}")
        self.reference = reference
        self.lead_samples = int(lead_samples)
        self.step_s = float(step_s)

    def at_step(self, k: int) -> np.ndarray:
        """The output at step k: r((k + L)·Ts)."""
        return self.reference(sample_time_of_step(k, self.step_s, self.lead_samples))

    def sample_steps(self, n_steps: int, first: int = 0) -> np.ndarray:
        """Outputs at steps first … first + n_steps − 1, shape (n_steps, 6)."""
        k = np.arange(first, first + n_steps, dtype=np.int64) + self.lead_samples
        return self.reference.sample(k * self.step_s)


# ---------------------------------------------------------------------------------
# static inverse (spec §3)


def _g_inverse(params: StageParameters) -> np.ndarray:
    return np.linalg.inv(StageDynamics(params).static_gain)


def static_leg_voltages(params: StageParameters, poses: np.ndarray) -> np.ndarray:
    """Leg voltages the linear static plant needs for ``poses`` (N, 6): V_b + G⁻¹ q (§3)."""
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    return params.V_bias + q @ _g_inverse(params).T


def stroke_voltages(params: StageParameters, sign: float = 1.0) -> dict[str, np.ndarray]:
    """Per-DOF extreme leg voltages of spec §3: V_b ± ΔV, ΔV the G⁻¹ column scaled to 50 V.

    ``sign`` = +1 (default) gives the + extreme (pose +stroke/2 on that DOF), −1 the − one.
    """
    Ginv = _g_inverse(params)
    half = min(params.V_max - params.V_bias, params.V_bias - params.V_min)
    out: dict[str, np.ndarray] = {}
    for j, axis in enumerate(AXES):
        col = Ginv[:, j]
        v = params.V_bias + math.copysign(1.0, sign) * half * col / np.max(np.abs(col))
        out[axis] = np.clip(v, params.V_min, params.V_max)  # rounding at the exact extremes
    return out


# ---------------------------------------------------------------------------------
# scenarios (spec §6)

_ALIASES: dict[str, int] = {
    "steps": 1,
    "step": 1,
    "step-xyz": 1,
    "steps-xyz": 1,
    "strokes": 2,
    "stroke": 2,
    "open-loop": 2,
    "staircase": 3,
    "resolution": 3,
    "stairs": 3,
    "sine-y": 4,
    "y-sine": 4,
    "sine": 4,
    "circle-xy": 5,
    "xy-circle": 5,
    "circle": 5,
    "sines": 6,
    "six-sines": 6,
    "single-axis-sines": 6,
    "sine-6": 6,
    "circle-yz": 7,
    "yz-circle": 7,
    "eq21": 8,
    "eq-21": 8,
    "lissajous": 8,
    "lissajous-xy": 8,
    "pentagon": 9,
    "pentagon-xz": 9,
    "xz-pentagon": 9,
    "helix": 10,
    "eq22": 10,
    "eq-22": 10,
}


def scenario_number(k: int | str) -> int:
    """1 … 10 from ``5``, ``"5"``, ``"e5"``, ``"E5"`` or an alias such as ``"circle-xy"``."""
    if isinstance(k, bool):
        raise ReferenceError(f"unknown scenario {k!r}")
    if isinstance(k, int):
        n = k
    else:
        key = str(k).strip().lower().replace("_", "-").replace(" ", "-")
        if key in _ALIASES:
            n = _ALIASES[key]
        else:
            digits = key[1:] if key.startswith("e") else key
            if not digits.isdigit():
                raise ReferenceError(f"unknown scenario {k!r} (E1 … E10 or one of {sorted(_ALIASES)})")
            n = int(digits)
    if not 1 <= n <= 10:
        raise ReferenceError(f"unknown scenario {k!r}: experiments are E1 … E10 (spec §6)")
    return n


def _zeros(t: np.ndarray) -> np.ndarray:
    return np.zeros((t.size, 6))


def _e1(p: StageParameters) -> Reference:
    steps = tuple(
        StepEvent(axis, i * p.e1_axis_s + p.e1_step_time_s, p.e1_step, (i + 1) * p.e1_axis_s)
        for i, axis in enumerate(E1_AXES)
    )

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        for s in steps:
            out[:, s.axis] = np.where((t >= s.time_s) & (t < s.end_s), s.size, 0.0)
        return out

    return Reference(
        "E1 steps X, Y, Z",
        len(steps) * p.e1_axis_s,
        None,
        E1_AXES,
        f,
        "steps",
        1,
        steps=steps,
        settle_band=p.e1_settle_band,
        settle_guard_s=p.e1_settle_guard_s,
    )


def _e2(p: StageParameters) -> Reference:
    plus, minus = stroke_voltages(p, +1.0), stroke_voltages(p, -1.0)
    strokes = StageDynamics(p).strokes()
    h = p.e2_hold_s
    segments = tuple(AxisSegment(j, 2 * j * h, 2 * (j + 1) * h) for j in range(6))
    v_plus = np.array([plus[a] for a in AXES])
    v_minus = np.array([minus[a] for a in AXES])

    def index(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = np.clip(np.floor(t / h).astype(np.int64), 0, 11)
        return n // 2, n % 2 == 0  # DOF, in its + hold

    def f(t: np.ndarray) -> np.ndarray:
        j, positive = index(t)
        out = _zeros(t)
        out[np.arange(t.size), j] = np.where(positive, 0.5, -0.5) * strokes[j]
        return out

    def volts(t: np.ndarray) -> np.ndarray:
        j, positive = index(t)
        return np.where(positive[:, None], v_plus[j], v_minus[j])

    return Reference(
        "E2 strokes (open loop)",
        12 * h,
        None,
        tuple(range(6)),
        f,
        "strokes",
        2,
        segments=segments,
        volts=volts,
        strokes=tuple(float(s) for s in strokes),
    )


def _e3(p: StageParameters) -> Reference:
    h, n = p.e3_hold_s, p.e3_count
    seg = (n + 1) * h
    stairs = tuple(
        StairStep(a, i, a * seg + i * h, a * seg + (i + 1) * h, i * p.e3_steps[a])
        for a in range(6)
        for i in range(n + 1)
    )
    steps = np.array(p.e3_steps)

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        a = np.floor(t / seg).astype(np.int64)
        i = np.clip(np.floor((t - a * seg) / h).astype(np.int64), 0, n)
        inside = (a >= 0) & (a < 6)
        rows = np.nonzero(inside)[0]
        out[rows, a[rows]] = i[rows] * steps[a[rows]]
        return out

    return Reference(
        "E3 resolution staircase",
        6 * seg,
        None,
        tuple(range(6)),
        f,
        "staircase",
        3,
        staircase=stairs,
        stair_window_s=p.e3_window_s,
        stair_sigma_factor=p.e3_sigma_factor,
    )


def _sine(p: StageParameters) -> Reference:
    f0 = p.sine_freq_hz
    amp = p.sine_pp_trans / 2

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, _IX["y"]] = amp * np.sin(2 * np.pi * f0 * t)
        return out

    return Reference("E4 Y sine", p.tracking_periods / f0, 1 / f0, (_IX["y"],), f, "tracking", 4)


def _circle(p: StageParameters, first: str, second: str, number: int) -> Reference:
    f0, rad = p.circle_freq_hz, p.circle_radius
    i, j = _IX[first], _IX[second]

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, i] = rad * np.cos(2 * np.pi * f0 * t)
        out[:, j] = rad * np.sin(2 * np.pi * f0 * t)
        return out

    name = f"E{number} {first.upper()}{second.upper()} circle"
    return Reference(name, p.tracking_periods / f0, 1 / f0, (i, j), f, "tracking", number)


def _e6(p: StageParameters) -> Reference:
    f0, L = p.sine_freq_hz, p.e6_axis_s
    pp = (p.sine_pp_trans, p.sine_pp_trans, p.sine_pp_alpha, p.sine_pp_tilt, p.sine_pp_tilt, p.sine_pp_trans)
    amps = np.array(pp) / 2
    segments = tuple(AxisSegment(a, a * L, (a + 1) * L) for a in range(6))

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        a = np.floor(t / L).astype(np.int64)
        rows = np.nonzero((a >= 0) & (a < 6))[0]
        out[rows, a[rows]] = amps[a[rows]] * np.sin(2 * np.pi * f0 * (t[rows] - a[rows] * L))
        return out

    return Reference("E6 six single-axis sines", 6 * L, 1 / f0, tuple(range(6)), f, "segments", 6, segments=segments)


def _e8(p: StageParameters) -> Reference:
    w = 2 * np.pi / p.e8_period_s  # π rad/s for the paper's 2 s
    a, b = p.e8_slow_amp, p.e8_fast_amp

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, _IX["x"]] = a * np.sin(w * t - np.pi / 2) + b * np.sin(8 * w * t - np.pi / 2)
        out[:, _IX["y"]] = a * np.sin(w * t) + b * np.sin(8 * w * t)
        return out

    T = p.e8_period_s
    return Reference("E8 eq (21) XY", p.tracking_periods * T, T, (_IX["x"], _IX["y"]), f, "tracking", 8)


def _e9(p: StageParameters) -> Reference:
    lap, rad = p.e9_lap_s, p.e9_circumradius
    ang = 2 * np.pi * np.arange(6) / 5
    vx, vz = rad * np.cos(ang), rad * np.sin(ang)  # vertex 5 = vertex 0

    def f(t: np.ndarray) -> np.ndarray:
        s = np.mod(t, lap) / lap * 5
        e = np.minimum(np.floor(s).astype(np.int64), 4)
        u = s - e
        out = _zeros(t)
        out[:, _IX["x"]] = vx[e] + u * (vx[e + 1] - vx[e])
        out[:, _IX["z"]] = vz[e] + u * (vz[e + 1] - vz[e])
        return out

    return Reference("E9 XZ pentagon", p.tracking_periods * lap, lap, (_IX["x"], _IX["z"]), f, "tracking", 9)


def _e10(p: StageParameters) -> Reference:
    w, rad, rate, T = 2 * np.pi * p.e10_freq_hz, p.e10_radius, p.e10_rise_rate, p.e10_duration_s

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, _IX["x"]] = rad * np.sin(w * t)
        out[:, _IX["y"]] = -rad * np.cos(w * t)
        out[:, _IX["z"]] = rate * np.clip(t, 0.0, T)
        return out

    axes = (_IX["x"], _IX["y"], _IX["z"])
    return Reference("E10 helix eq (22)", T, 1 / p.e10_freq_hz, axes, f, "tracking", 10)


_BUILDERS: dict[int, Callable[[StageParameters], Reference]] = {
    1: _e1,
    2: _e2,
    3: _e3,
    4: _sine,
    5: lambda p: _circle(p, "x", "y", 5),
    6: _e6,
    7: lambda p: _circle(p, "y", "z", 7),
    8: _e8,
    9: _e9,
    10: _e10,
}


def scenario_reference(k: int | str, params: StageParameters | None = None) -> Reference:
    """Experiment Ek of spec §6 (k = 1 … 10 or an alias), centred on home (§0)."""
    p = params if params is not None else load_parameters()
    return _BUILDERS[scenario_number(k)](p)


# ---------------------------------------------------------------------------------
# CSV references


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
    over = np.abs(poses) > half * (1 + _BOUND_RTOL)
    if over.any():
        r, j = (int(x) for x in np.argwhere(over)[0])
        raise ReferenceError(
            f"{where(r + 1, AXES[j])}: {float(poses[r, j])!r} is outside the stroke ±{float(half[j])!r} about home (§3)"
        )
    Ginv = _g_inverse(params)
    volts = params.V_bias + poses @ Ginv.T
    tol = _BOUND_RTOL * (params.V_max - params.V_min)
    out = (volts < params.V_min - tol) | (volts > params.V_max + tol)
    if out.any():
        r, leg = (int(x) for x in np.argwhere(out)[0])
        j = int(np.argmax(np.abs(Ginv[leg] * poses[r])))
        raise ReferenceError(
            f"{where(r + 1, AXES[j])}: the pose needs {volts[r, leg]:.3f} V on leg d{leg + 1}, outside "
            f"{params.V_min} … {params.V_max} V (static inverse, §3; largest share from {AXES[j]!r})"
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
            if len(pending) > limit or not chunk:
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


# ---------------------------------------------------------------------------------
# helpers shared by the Trajectory FMU and the direct loop


def sample_time_of_step(k: int, step_s: float, lead_samples: int = 0) -> float:
    """The time the reference is read at, at step k with lead L: (k + L)·h (INTERFACES §2).

    The direct loop (vectorised, ``(k + L) * h`` over all k) and the Trajectory FMU use
    this same expression, so both evaluate r at bit-identical times.
    """
    return (k + lead_samples) * step_s


def transformed(
    reference: Reference,
    amplitude_scale: float = 1.0,
    frequency_scale: float = 1.0,
    centre: tuple[float, ...] = (0.0,) * 6,
) -> Reference:
    """``c + a · r(f · t)``: the Trajectory FMU's amplitude/frequency/centre parameters.

    The identity (a = f = 1, c = 0) returns ``reference`` itself, so the default FMU
    evaluates exactly the library's reference.
    """
    if amplitude_scale == 1.0 and frequency_scale == 1.0 and not any(centre):
        return reference
    if not frequency_scale > 0:
        raise ReferenceError(f"frequency_scale must be > 0, got {frequency_scale!r}")
    c = np.asarray(centre, dtype=float).reshape(1, 6)
    base = reference.function

    def f(t: np.ndarray) -> np.ndarray:
        return c + amplitude_scale * np.asarray(base(t * frequency_scale), dtype=float).reshape(-1, 6)

    period = None if reference.period_s is None else reference.period_s / frequency_scale
    return Reference(
        name=f"{reference.name} (scaled)",
        duration_s=reference.duration_s / frequency_scale,
        period_s=period,
        moving_axes=reference.moving_axes,
        function=f,
        kind="tracking" if reference.kind in ("tracking", "segments") else reference.kind,
        scenario=reference.scenario,
    )


# ---------------------------------------------------------------------------------
# starting away from the stage: ramp-in


def smoothstep5(u: np.ndarray) -> np.ndarray:
    """The quintic smoothstep s(u) = 10u³ − 15u⁴ + 6u⁵ on [0, 1], 0 below, 1 above.

    s(0) = 0, s(1) = 1 and s', s'' vanish at both ends: a blend with it starts and ends
    without a jump in position, velocity or acceleration.
    """
    v = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return v * v * v * (10.0 + v * (-15.0 + 6.0 * v))


def ramp_in(reference: Reference, ramp_s: float, start_pose: tuple[float, ...] = (0.0,) * 6) -> Reference:
    """``reference`` blended in from ``start_pose`` (default home, MODEL.md §0) over ``ramp_s``.

    r_S(t) = p₀ + s(t / S) · (r(t) − p₀), s = :func:`smoothstep5`: p₀ at t ≤ 0, r(t)
    itself from t = S on, and in between a blend with continuous position, velocity
    and acceleration at both ends (r being smooth). The Trajectory FMU (parameter
    ``ramp_in_s``) and the direct loop use this function; a lead (INTERFACES.md §2)
    reads the blended reference ahead. Scoring compares with the raw ``reference``
    from S on. ``ramp_s`` = 0 returns ``reference`` itself.
    """
    if not (math.isfinite(ramp_s) and ramp_s >= 0):
        raise ReferenceError(f"ramp-in time must be a finite number >= 0 s, got {ramp_s!r}")
    if ramp_s == 0:
        return reference
    p0 = np.asarray(start_pose, dtype=float).reshape(1, 6)
    base = reference.function

    def f(t: np.ndarray) -> np.ndarray:
        r = np.asarray(base(t), dtype=float).reshape(-1, 6)
        w = smoothstep5(t / ramp_s).reshape(-1, 1)
        return p0 + w * (r - p0)

    return Reference(
        name=f"{reference.name} (ramp-in {ramp_s:g} s)",
        duration_s=reference.duration_s,
        period_s=reference.period_s,
        moving_axes=reference.moving_axes,
        function=f,
        kind=reference.kind,
        scenario=reference.scenario,
    )


def start_offsets(
    reference: Reference, params: StageParameters, start_pose: tuple[float, ...] = (0.0,) * 6
) -> tuple[dict[str, float], tuple[str, ...]]:
    """r(0) − the stage's initial pose per axis, and the axes where it exceeds 3σ of the sensor noise.

    σ per axis is the parameter file's ``noise_sigma`` (MODEL.md §4); the threshold is
    :data:`START_OFFSET_SIGMAS` σ.
    """
    offset = reference(0.0) - np.asarray(start_pose, dtype=float)
    limit = START_OFFSET_SIGMAS * np.asarray(params.noise_sigma, dtype=float)
    offsets = {a: float(offset[j]) for j, a in enumerate(AXES)}
    away = tuple(a for j, a in enumerate(AXES) if abs(offset[j]) > limit[j])
    return offsets, away
