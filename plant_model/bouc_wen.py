"""Rate-independent Bouc-Wen hysteresis in the voltage domain, integrated exactly (docs/model.md §4).

``dh = α dV − β |dV| h − γ dV |h|`` (at h = 0, sgn h = sgn dV). For fixed signs
s = sgn dV and sgn h the equation is linear in h: with ``λ = β s + γ sgn h``,

    h(V) = α/λ + (h_s − α/λ) e^(−λ (V − V_s))        (λ ≠ 0)
    h(V) = h_s + α (V − V_s)                           (λ = 0)

from (V_s, h_s). When sgn h_s ≠ s the path crosses h = 0 at most once per monotone
step, at ``V_s + ln(1 − λ h_s/α)/λ`` (``V_s − h_s/α`` when λ = 0): the step is split
there and continued with λ = (β + γ) s. No sub-steps, so the response is continuous in
the command (a µV change of the command changes h by O(µV)).

The force of the stage uses the voltage-equivalent drive ``κ [(V − V_b) − (h − h_0)]``
(docs/model.md §2 eq 11 about home). κ and h_0 are derived from the coefficients here, never
stored in the parameter file: :func:`initial_state` (h_0), :func:`loop_gain` (κ),
:func:`loop_width` (the loop's width, spec: 12.3 %).
"""

from __future__ import annotations

from collections.abc import Sequence
from math import expm1, inf, log1p

import numpy as np

from .parameters import StageParameters

__all__ = [
    "BoucWenCoefficients",
    "BoucWen",
    "advance_h",
    "initial_state",
    "periodic_loop",
    "loop_gain",
    "loop_width",
]


class BoucWenCoefficients:
    """α, β, γ with the four λ = β s + γ sgn h and their α/λ precomputed (0 where λ = 0)."""

    __slots__ = ("alpha", "beta", "gamma", "lam_pp", "lam_pn", "lam_np", "lam_nn", "al_pp", "al_pn", "al_np", "al_nn")

    def __init__(self, alpha: float, beta: float, gamma: float) -> None:
        if not (alpha >= 0 and beta >= 0 and gamma >= 0):
            raise ValueError(f"Bouc-Wen coefficients must be >= 0, got α={alpha}, β={beta}, γ={gamma}")
        self.alpha, self.beta, self.gamma = float(alpha), float(beta), float(gamma)
        # λ for (sgn dV, sgn h): pp = (+, +), pn = (+, −), np = (−, +), nn = (−, −)
        self.lam_pp = self.beta + self.gamma
        self.lam_pn = self.beta - self.gamma
        self.lam_np = -self.beta + self.gamma
        self.lam_nn = -self.beta - self.gamma
        a = self.alpha
        self.al_pp, self.al_pn, self.al_np, self.al_nn = (
            a / lam if lam != 0.0 else 0.0 for lam in (self.lam_pp, self.lam_pn, self.lam_np, self.lam_nn)
        )

    @classmethod
    def from_params(cls, p: StageParameters) -> BoucWenCoefficients:
        h = p.hysteresis
        return cls(h.bw_alpha, h.bw_beta, h.bw_gamma)


def advance_h(h: float, dv: float, c: BoucWenCoefficients) -> float:
    """h after a monotone voltage change ``dv`` from state ``h`` (exact, docs/model.md §4).

    Closed form per segment: ``h + (h − α/λ)(e^(−λ dv) − 1)`` (``h + α dv`` when λ = 0),
    split once at the zero crossing of h when sgn h ≠ sgn dv; at h = 0, sgn h = sgn dv.
    """
    if dv > 0.0:
        if h >= 0.0:
            lam, al = c.lam_pp, c.al_pp
        else:
            lam, al = c.lam_pn, c.al_pn
            alpha = c.alpha
            if alpha > 0.0:  # does h reach 0 within dv? then continue from 0 with (+, +)
                if lam == 0.0:
                    dv0 = -h / alpha
                else:
                    arg = -lam * h / alpha  # (1 − λ h/α) − 1
                    dv0 = log1p(arg) / lam if arg > -1.0 else inf
                if dv0 < dv:
                    h, dv, lam, al = 0.0, dv - dv0, c.lam_pp, c.al_pp
    elif dv < 0.0:
        if h <= 0.0:
            lam, al = c.lam_nn, c.al_nn
        else:
            lam, al = c.lam_np, c.al_np
            alpha = c.alpha
            if alpha > 0.0:
                if lam == 0.0:
                    dv0 = -h / alpha
                else:
                    arg = -lam * h / alpha
                    dv0 = log1p(arg) / lam if arg > -1.0 else -inf
                if dv0 > dv:
                    h, dv, lam, al = 0.0, dv - dv0, c.lam_nn, c.al_nn
    else:
        return h
    if lam == 0.0:
        return h + c.alpha * dv
    return h + (h - al) * expm1(-lam * dv)


class BoucWen:
    """Six independent channels of Bouc-Wen hysteresis (state ``h``, V).

    ``advance(v_from, v_to)`` moves every channel along the monotone path v_from → v_to.
    """

    __slots__ = ("coeffs", "h")

    def __init__(self, coeffs: BoucWenCoefficients, h: Sequence[float] | None = None, channels: int = 6) -> None:
        self.coeffs = coeffs
        self.h: list[float] = [0.0] * channels if h is None else [float(x) for x in h]

    @classmethod
    def from_params(cls, p: StageParameters) -> BoucWen:
        """Channels settled at home: h = h_0 (a first V_min → V_bias ramp from h = 0)."""
        c = BoucWenCoefficients.from_params(p)
        return cls(c, [initial_state(c, p.actuator.V_min, p.actuator.V_bias)] * 6)

    def advance(self, v_from: Sequence[float], v_to: Sequence[float]) -> list[float]:
        """Advance each channel from ``v_from[i]`` to ``v_to[i]`` (monotone path); returns h."""
        c = self.coeffs
        self.h = [advance_h(h, b - a, c) for h, a, b in zip(self.h, v_from, v_to, strict=True)]
        return self.h


def initial_state(c: BoucWenCoefficients, v_min: float, v_bias: float) -> float:
    """h_0: h after a first ``v_min → v_bias`` ramp from h = 0 (docs/model.md §4: 6.485 V)."""
    return advance_h(0.0, v_bias - v_min, c)


def periodic_loop(c: BoucWenCoefficients, v_min: float, v_max: float, tol: float = 1e-15) -> tuple[float, float]:
    """(h at v_min, h at v_max) of the periodic v_min ↔ v_max loop (fixed point of one cycle)."""
    h_lo = 0.0
    span = v_max - v_min
    for _ in range(10000):
        h_hi = advance_h(h_lo, span, c)
        new = advance_h(h_hi, -span, c)
        if abs(new - h_lo) <= tol * max(1.0, abs(new)):
            h_lo = new
            break
        h_lo = new
    return h_lo, advance_h(h_lo, span, c)


def loop_gain(c: BoucWenCoefficients, v_min: float, v_max: float) -> float:
    """κ = span / (span − Δh) with Δh = h(v_max) − h(v_min) on the periodic loop (docs/model.md §4: 1.168).

    With it the drive ``κ [(V − V_b) − (h − h_0)]`` spans the same ``v_max − v_min``
    V-equivalent over the periodic loop as the linear plant does, so §3's strokes hold.
    """
    h_lo, h_hi = periodic_loop(c, v_min, v_max)
    span = v_max - v_min
    return span / (span - (h_hi - h_lo))


def loop_width(c: BoucWenCoefficients, v_min: float, v_max: float, points: int = 2001) -> float:
    """Width of the periodic v_min ↔ v_max loop, percent.

    Definition: with the output y(V) = κ [(V − V_b) − (h − h_0)], ascending branch
    y_a(V) (the v_min → v_max half of the periodic loop) and descending branch y_d(V),
    width = max over V in [v_min, v_max] of (y_d(V) − y_a(V)), divided by the loop's
    output span y(v_max) − y(v_min) (= v_max − v_min by the choice of κ), times 100.
    y_d − y_a = κ (h_a(V) − h_d(V)); evaluated exactly on a grid of ``points`` voltages
    and refined by a bounded scalar search around the grid maximum.
    """
    from scipy.optimize import minimize_scalar

    h_lo, h_hi = periodic_loop(c, v_min, v_max)
    kappa = loop_gain(c, v_min, v_max)
    span = v_max - v_min

    def gap(v: float) -> float:
        h_a = advance_h(h_lo, v - v_min, c)
        h_d = advance_h(h_hi, v - v_max, c)
        return kappa * (h_a - h_d)

    grid = np.linspace(v_min, v_max, points)
    gaps = np.array([gap(v) for v in grid])
    k = int(np.argmax(gaps))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, points - 1)]
    best = float(gaps[k])
    if hi > lo:
        res = minimize_scalar(lambda v: -gap(v), bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
        best = max(best, -float(res.fun))
    return 100.0 * best / (kappa * (span - (h_hi - h_lo)))
