"""Pose references: what a reference is, and what every reference shares.

Spec docs/model.md §0 (pose order, every reference centred on home), §3 (static inverse,
strokes); docs/interfaces.md §2 (lead). The direct loop, the Trajectory FMU and the harness
use these; the references themselves come from :mod:`controller.catalogue` (E1 … E10
of docs/model.md §6) and :mod:`controller.reference_csv` (a CSV file).

- :class:`Reference`: r(t) (SI, pose order, about home), vectorised, with what scoring
  needs to know of its structure (steps, staircase, segments, E2's voltages);
- :class:`LeadingReference` and :func:`sample_time_of_step`: the lead L (docs/interfaces.md §2);
- :func:`static_leg_voltages`, :func:`stroke_voltages`: the linear static inverse (§3);
- :func:`transformed`: the Trajectory FMU's amplitude/frequency/centre parameters;
- :func:`ramp_in` with :func:`smoothstep5`: a reference that starts away from the stage
  blended in from home over S seconds — the one implementation the Trajectory FMU
  (``ramp_in_s``) and the direct loop share.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..plant_model.conventions import POSE_AXES
from ..plant_model.dynamics import StageDynamics
from ..plant_model.parameters import StageParameters

__all__ = [
    "ReferenceError",
    "StepEvent",
    "StairStep",
    "AxisSegment",
    "Reference",
    "LeadingReference",
    "sample_time_of_step",
    "g_inverse",
    "stroke_voltages",
    "static_leg_voltages",
    "transformed",
    "smoothstep5",
    "ramp_in",
]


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
    ``strokes`` (E2), ``staircase`` (E3); the scoring constants of docs/model.md §6 are the
    harness's (:mod:`harness.policy`).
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
    """The Trajectory with lead L: at step k it outputs r(t_k + L·Ts) (docs/interfaces.md §2).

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
# static inverse (docs/model.md §3)


def g_inverse(params: StageParameters) -> np.ndarray:
    """G⁻¹: leg volts per unit pose of the linear static plant (§3)."""
    return np.linalg.inv(StageDynamics(params).static_gain)


def static_leg_voltages(params: StageParameters, poses: np.ndarray) -> np.ndarray:
    """Leg voltages the linear static plant needs for ``poses`` (N, 6): V_b + G⁻¹ q (§3)."""
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    return params.actuator.V_bias + q @ g_inverse(params).T


def stroke_voltages(params: StageParameters, sign: float = 1.0) -> dict[str, np.ndarray]:
    """Per-DOF extreme leg voltages of docs/model.md §3: V_b ± ΔV, ΔV the G⁻¹ column scaled to 50 V.

    ``sign`` = +1 (default) gives the + extreme (pose +stroke/2 on that DOF), −1 the − one.
    """
    Ginv = g_inverse(params)
    a = params.actuator
    half = min(a.V_max - a.V_bias, a.V_bias - a.V_min)
    out: dict[str, np.ndarray] = {}
    for j, axis in enumerate(POSE_AXES):
        col = Ginv[:, j]
        v = a.V_bias + math.copysign(1.0, sign) * half * col / np.max(np.abs(col))
        out[axis] = np.clip(v, a.V_min, a.V_max)  # rounding at the exact extremes
    return out


# ---------------------------------------------------------------------------------
# transforms shared by the Trajectory FMU and the direct loop


def sample_time_of_step(k: int, step_s: float, lead_samples: int = 0) -> float:
    """The time the reference is read at, at step k with lead L: (k + L)·h (docs/interfaces.md §2).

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
    """``reference`` blended in from ``start_pose`` (default home, docs/model.md §0) over ``ramp_s``.

    r_S(t) = p₀ + s(t / S) · (r(t) − p₀), s = :func:`smoothstep5`: p₀ at t ≤ 0, r(t)
    itself from t = S on, and in between a blend with continuous position, velocity
    and acceleration at both ends (r being smooth). The Trajectory FMU (parameter
    ``ramp_in_s``) and the direct loop use this function; a lead (docs/interfaces.md §2)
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
