"""Learning across periods: a repetitive-control layer on the DMPC's reference (docs/tracking.md §3).

For a reference of period N samples the layer keeps a correction c(n), n = 0 … N−1 (task
space, SI), added to the reference the DMPC receives: at sample k the led reference
r(t_k + L Ts) enters the preview as ``r + c((k + L) mod N)``. After the step the error of
this sample, ``e(k) = r(t_k) − q_meas(t_k)`` (``r(t_k)`` is the preview's oldest entry
less the correction it carries), updates the memory:

    v(n) = c(n) + γ e(k),  n = k mod N   (γ replaced by 0 over the first period),
    c(n − m) = Σ_{h=−m…m} q_h v(n − m + h)   (indices mod N)

q the zero-phase Q filter (a Hann window of 2m + 1 taps, normalised to sum 1, so
|Q(e^{jω})| ≤ 1 with equality only at ω = 0), γ the learning gain. Every correction a
push reads was last written N − L − m > 0 samples before (the settings require
N > L + m), so each period reads the previous period's learning. The first period (its start
transient: a reference that starts away from the stage) is not learned. Convergence condition
(§3): ``|Q(e^{jω}) (1 − γ T(e^{jω}))| < 1`` at every frequency, T the closed loop from
reference to measured pose.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["PeriodicLearning", "q_filter_taps", "LEARN_M_MAX"]

LEARN_M_MAX = 64  # the largest Q-filter half-width (the native DMPC's compile-time maximum)


def q_filter_taps(m: int) -> np.ndarray:
    """The Q filter's 2m + 1 taps: q_h ∝ cos²(π h / (2(m + 1))), h = −m … m, summing to 1."""
    q = [math.cos(math.pi * h / (2.0 * (m + 1))) for h in range(-m, m + 1)]
    q = [t * t for t in q]
    total = 0.0
    for t in q:  # left to right, as the C twin sums
        total += t
    return np.array([t / total for t in q])


class PeriodicLearning:
    """The learning memory of one DMPC (see the module docstring); ``period`` 0 = off."""

    def __init__(self, period: int, gain: float, halfwidth: int) -> None:
        self.period, self.gain, self.m = int(period), float(gain), int(halfwidth)
        self.on = self.period > 0
        n = max(self.period, 1)
        self.taps = q_filter_taps(self.m)
        self.c = np.zeros((n, 6))
        self.v = np.zeros((n, 6))
        self.phase = 0
        self.seen = 0  # samples seen, saturating at the period: the first period is not learned
        self._e = np.zeros(6)

    def reset(self) -> None:
        """Forget what was learned; phase 0 is the next sample."""
        self.c[:] = 0.0
        self.v[:] = 0.0
        self.phase = 0
        self.seen = 0

    def corrected(self, reference_pose: Any, lead: int) -> np.ndarray:
        """``r + c((k + L) mod N)`` for the led reference of this sample."""
        return np.asarray(reference_pose, dtype=float) + self.c[(self.phase + lead) % self.period]

    def update(self, oldest: np.ndarray, measured_pose: np.ndarray) -> None:
        """Learn this sample's error and advance the phase (module docstring)."""
        N, m, n = self.period, self.m, self.phase
        c, v, e = self.c, self.v, self._e
        np.subtract(oldest, c[n], out=e)
        e -= measured_pose
        if self.seen < N:
            self.seen += 1
            e[:] = 0.0
        v[n] = c[n] + self.gain * e
        j = (n - m) % N
        acc = np.zeros(6)
        for h in range(-m, m + 1):
            acc += self.taps[h + m] * v[(j + h) % N]
        c[j] = acc
        self.phase = (n + 1) % N

    # ------------------------------------------------------------------ state
    def snapshot(self) -> dict[str, Any]:
        """``learning_phase``, ``learning_seen`` and ``learning_c``, ``learning_v`` (N × 6 each, flat)."""
        return {
            "learning_phase": self.phase,
            "learning_seen": self.seen,
            "learning_c": self.c.ravel().copy(),
            "learning_v": self.v.ravel().copy(),
        }

    def check(self, state: dict[str, Any]) -> None:
        """Refuse a learning state this layer cannot continue from (one line naming the field)."""
        n = max(self.period, 1)
        phase, seen = int(state.get("learning_phase", 0)), int(state.get("learning_seen", 0))
        if not 0 <= phase < n:
            raise ValueError(f"DMPC state: learning_phase must lie in 0 … {n - 1}, got {phase}")
        if not 0 <= seen <= self.period:
            raise ValueError(f"DMPC state: learning_seen must lie in 0 … {self.period}, got {seen}")
        for k in ("learning_c", "learning_v"):
            a = np.asarray(state.get(k, self.c.ravel()), dtype=float)
            if a.shape != (self.c.size,):
                raise ValueError(f"DMPC state: {k} must hold {self.c.size} values, got {a.size}")
            if not np.isfinite(a).all():
                raise ValueError(f"DMPC state: {k} must be finite")

    def restore(self, state: dict[str, Any]) -> None:
        """Back to a :meth:`snapshot` (after :meth:`check`)."""
        self.phase = int(state["learning_phase"])
        self.seen = int(state["learning_seen"])
        self.c[:] = np.asarray(state["learning_c"], dtype=float).reshape(self.c.shape)
        self.v[:] = np.asarray(state["learning_v"], dtype=float).reshape(self.v.shape)
