"""The experiments E1 … E10 of docs/model.md §6, built from the parameter file.

Every formula starts at t = 0 where the paper's starts; the paper's sensor-zero centres
are subtracted (e.g. E5 ``x = R cos 2πft, y = R sin 2πft``, so the first period holds
an R jump in x, which the error window excludes). The constants are the
``[experiments]`` entries of the file (:class:`Experiments`; the scoring constants of
that section are the harness's, :mod:`harness.policy`).

- E1 (steps): for each of X, Y, Z in turn a segment of ``e1_axis_s``; the axis steps by
  ``e1_step`` at ``e1_step_time_s`` into its segment and returns to 0 at the segment's
  end, so every segment starts from home (the return's transient is the next segment's
  first ``e1_step_time_s``).
- E2 (strokes, open loop): per DOF a hold of ``e2_hold_s`` at the + extreme voltages of
  §3 (:func:`controller.references.stroke_voltages`), then one at the − extreme; the
  reference pose is the linear static pose ±stroke/2, the leg voltages are
  :attr:`Reference.volts`.
- E3 (staircase): per axis (pose order) one hold at 0, then ``e3_count`` steps of
  ``e3_steps[axis]``, each held ``e3_hold_s``; the axis returns to 0 when the next axis'
  segment starts (its level-0 hold).
- E6: the six single-axis sines in pose order, each ``e6_axis_s`` long, each starting at
  0 (``A sin 2πf(t − t_i)``) and back at 0 after its segment; scored per segment.
- E9: regular pentagon in XZ, first vertex at (x, z) = (R, 0), counter-clockwise
  (x towards z), constant speed along the edges, one lap per ``e9_lap_s``.
- The AFM raster (:func:`raster_reference`, docs/tracking.md §5), not one of E1 … E10:
  x a triangle of ``raster_pp`` peak to peak at ``raster_freq_hz`` through home at t = 0
  (rising), y one line of ``raster_line_step`` per half period, each line step a quintic
  smoothstep over ``raster_step_s`` centred on the x turnaround; ``raster_periods``
  periods, scored after ``raster_skip_periods``.
- Periodic references (E4 … E10 except E10's fixed 7.5 s) run ``tracking_periods``
  periods; E10's z ramp holds after ``e10_duration_s``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..plant_model.conventions import POSE_AXES
from ..plant_model.dynamics import StageDynamics
from ..plant_model.parameters import SectionRecord, StageParameters, load_parameters
from .references import AxisSegment, Reference, ReferenceError, StairStep, StepEvent, smoothstep5, stroke_voltages

__all__ = ["Experiments", "E1_AXES", "scenario_reference", "scenario_number", "raster_reference"]

_IX = {a: i for i, a in enumerate(POSE_AXES)}
# E1 steps X, then Y, then Z (docs/model.md §6 table: "steps X, Y, Z").
E1_AXES: tuple[int, ...] = (_IX["x"], _IX["y"], _IX["z"])


@dataclass(frozen=True)
class Experiments(SectionRecord):
    """The ``[experiments]`` entries that define E1 … E10 (SI; docs/model.md §6)."""

    e1_step: float
    e1_step_time_s: float
    e1_axis_s: float
    e3_steps: tuple[float, ...]
    e3_hold_s: float
    e3_count: int
    sine_freq_hz: float
    sine_pp_trans: float
    sine_pp_alpha: float
    sine_pp_tilt: float
    e6_axis_s: float
    circle_radius: float
    circle_freq_hz: float
    e8_slow_amp: float
    e8_fast_amp: float
    e8_period_s: float
    e9_circumradius: float
    e9_lap_s: float
    e10_radius: float
    e10_freq_hz: float
    e10_rise_rate: float
    e10_duration_s: float
    tracking_periods: int
    e2_hold_s: float
    raster_freq_hz: float
    raster_pp: float
    raster_line_step: float
    raster_step_s: float
    raster_periods: int
    raster_skip_periods: int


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
        raise ReferenceError(f"unknown scenario {k!r}: experiments are E1 … E10 (docs/model.md §6)")
    return n


def _zeros(t: np.ndarray) -> np.ndarray:
    return np.zeros((t.size, 6))


def _e1(x: Experiments, params: StageParameters) -> Reference:
    steps = tuple(
        StepEvent(axis, i * x.e1_axis_s + x.e1_step_time_s, x.e1_step, (i + 1) * x.e1_axis_s)
        for i, axis in enumerate(E1_AXES)
    )

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        for s in steps:
            out[:, s.axis] = np.where((t >= s.time_s) & (t < s.end_s), s.size, 0.0)
        return out

    return Reference(
        "E1 steps X, Y, Z",
        len(steps) * x.e1_axis_s,
        None,
        E1_AXES,
        f,
        "steps",
        1,
        steps=steps,
    )


def _e2(x: Experiments, params: StageParameters) -> Reference:
    plus, minus = stroke_voltages(params, +1.0), stroke_voltages(params, -1.0)
    strokes = StageDynamics(params).strokes()
    h = x.e2_hold_s
    segments = tuple(AxisSegment(j, 2 * j * h, 2 * (j + 1) * h) for j in range(6))
    v_plus = np.array([plus[a] for a in POSE_AXES])
    v_minus = np.array([minus[a] for a in POSE_AXES])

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


def _e3(x: Experiments, params: StageParameters) -> Reference:
    h, n = x.e3_hold_s, x.e3_count
    seg = (n + 1) * h
    stairs = tuple(
        StairStep(a, i, a * seg + i * h, a * seg + (i + 1) * h, i * x.e3_steps[a])
        for a in range(6)
        for i in range(n + 1)
    )
    steps = np.array(x.e3_steps)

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
    )


def _sine(x: Experiments, params: StageParameters) -> Reference:
    f0 = x.sine_freq_hz
    amp = x.sine_pp_trans / 2

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, _IX["y"]] = amp * np.sin(2 * np.pi * f0 * t)
        return out

    return Reference("E4 Y sine", x.tracking_periods / f0, 1 / f0, (_IX["y"],), f, "tracking", 4)


def _circle(x: Experiments, first: str, second: str, number: int) -> Reference:
    f0, rad = x.circle_freq_hz, x.circle_radius
    i, j = _IX[first], _IX[second]

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, i] = rad * np.cos(2 * np.pi * f0 * t)
        out[:, j] = rad * np.sin(2 * np.pi * f0 * t)
        return out

    name = f"E{number} {first.upper()}{second.upper()} circle"
    return Reference(name, x.tracking_periods / f0, 1 / f0, (i, j), f, "tracking", number)


def _e6(x: Experiments, params: StageParameters) -> Reference:
    f0, L = x.sine_freq_hz, x.e6_axis_s
    pp = (x.sine_pp_trans, x.sine_pp_trans, x.sine_pp_alpha, x.sine_pp_tilt, x.sine_pp_tilt, x.sine_pp_trans)
    amps = np.array(pp) / 2
    segments = tuple(AxisSegment(a, a * L, (a + 1) * L) for a in range(6))

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        a = np.floor(t / L).astype(np.int64)
        rows = np.nonzero((a >= 0) & (a < 6))[0]
        out[rows, a[rows]] = amps[a[rows]] * np.sin(2 * np.pi * f0 * (t[rows] - a[rows] * L))
        return out

    return Reference("E6 six single-axis sines", 6 * L, 1 / f0, tuple(range(6)), f, "segments", 6, segments=segments)


def _e8(x: Experiments, params: StageParameters) -> Reference:
    w = 2 * np.pi / x.e8_period_s  # π rad/s for the paper's 2 s
    a, b = x.e8_slow_amp, x.e8_fast_amp

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, _IX["x"]] = a * np.sin(w * t - np.pi / 2) + b * np.sin(8 * w * t - np.pi / 2)
        out[:, _IX["y"]] = a * np.sin(w * t) + b * np.sin(8 * w * t)
        return out

    T = x.e8_period_s
    return Reference("E8 eq (21) XY", x.tracking_periods * T, T, (_IX["x"], _IX["y"]), f, "tracking", 8)


def _e9(x: Experiments, params: StageParameters) -> Reference:
    lap, rad = x.e9_lap_s, x.e9_circumradius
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

    return Reference("E9 XZ pentagon", x.tracking_periods * lap, lap, (_IX["x"], _IX["z"]), f, "tracking", 9)


def _e10(x: Experiments, params: StageParameters) -> Reference:
    w, rad, rate, T = 2 * np.pi * x.e10_freq_hz, x.e10_radius, x.e10_rise_rate, x.e10_duration_s

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        out[:, _IX["x"]] = rad * np.sin(w * t)
        out[:, _IX["y"]] = -rad * np.cos(w * t)
        out[:, _IX["z"]] = rate * np.clip(t, 0.0, T)
        return out

    axes = (_IX["x"], _IX["y"], _IX["z"])
    return Reference("E10 helix eq (22)", T, 1 / x.e10_freq_hz, axes, f, "tracking", 10)


_BUILDERS: dict[int, Callable[[Experiments, StageParameters], Reference]] = {
    1: _e1,
    2: _e2,
    3: _e3,
    4: _sine,
    5: lambda x, params: _circle(x, "x", "y", 5),
    6: _e6,
    7: lambda x, params: _circle(x, "y", "z", 7),
    8: _e8,
    9: _e9,
    10: _e10,
}


def scenario_reference(k: int | str, params: StageParameters | None = None) -> Reference:
    """Experiment Ek of docs/model.md §6 (k = 1 … 10 or an alias), centred on home (§0)."""
    p = params if params is not None else load_parameters()
    return _BUILDERS[scenario_number(k)](Experiments.of(p), p)


def _check_raster(name: str, v: float | None, default: float) -> float:
    x = default if v is None else v
    if isinstance(x, bool) or not isinstance(x, int | float) or not (np.isfinite(x) and x > 0):
        raise ReferenceError(f"raster {name} must be a finite number > 0, got {x!r}")
    return float(x)


def raster_reference(
    params: StageParameters | None = None, freq_hz: float | None = None, pp: float | None = None
) -> Reference:
    """The AFM raster (module docstring; docs/tracking.md §5); ``freq_hz``/``pp`` override the file's."""
    p = params if params is not None else load_parameters()
    x = Experiments.of(p)
    f0 = _check_raster("frequency (Hz)", freq_hz, x.raster_freq_hz)
    amp = _check_raster("peak-to-peak (m)", pp, x.raster_pp) / 2
    if not x.raster_step_s < 0.5 / f0:
        raise ReferenceError(f"raster_step_s = {x.raster_step_s!r} s must be shorter than half a period")
    period = 1.0 / f0
    turns = (0.25 + 0.5 * np.arange(2 * x.raster_periods)) * period  # x turnarounds: y steps there

    def f(t: np.ndarray) -> np.ndarray:
        out = _zeros(t)
        u = np.mod(t * f0 + 0.25, 1.0)
        out[:, _IX["x"]] = amp * (1.0 - 4.0 * np.abs(u - 0.5))
        s = (t[:, None] - turns[None, :]) / x.raster_step_s + 0.5
        out[:, _IX["y"]] = x.raster_line_step * smoothstep5(s).sum(axis=1)
        return out

    name = f"AFM raster {f0:g} Hz, {2 * amp * 1e6:g} µm"
    return Reference(name, x.raster_periods * period, period, (_IX["x"], _IX["y"]), f, "tracking", 0)
