"""Leg-space PI(D) baseline (docs/model.md §5, "PID baseline").

Six loops on the leg error ``e(k) = T (r(k) − q_meas(k))`` (m):

.. math::

    u(k) = \\mathrm{clip}\\big(u(k-1) + k_i T_s e(k) + k_p (e(k) - e(k-1)),\\ u_{min}, u_{max}\\big)

(velocity form: clipping u is its own anti-windup). Tunings: ``margins`` (default), the
highest integral gains — one for legs 1-3, one for legs 4-6 — keeping the phase/gain
margins with the loop broken at one leg and five closed, for the loop's
``loop_delay_samples`` (:mod:`controller.margins`); ``paper``: ``paper_hz`` on every
leg. "f Hz" means ``k_i = 2π f / g_ii``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..plant_model.parameters import StageParameters
from . import margins as _mg
from .inverse_kinematics import LegSpace
from .settings import PIDSettings

__all__ = ["PID"]


class PID:
    """Six leg-space PI loops (see module docstring).

    Attributes
    ----------
    k_i, k_p : numpy.ndarray
        Gains in use, V/(m s) and V/m.
    bandwidth_hz : numpy.ndarray
        ``k_i g_ii / 2π`` per leg.
    margins : controller.margins.LegMargins
        Gain (dB) and phase (deg) margins per leg for these gains on the model loop.
    """

    def __init__(self, params: StageParameters, settings: PIDSettings | None = None) -> None:
        st = settings if settings is not None else PIDSettings.from_parameters(params)
        if not isinstance(st, PIDSettings):
            raise TypeError(f"settings must be a PIDSettings, got {type(st).__name__}")
        self.params, self.settings = params, st
        self.legs = LegSpace(params, 1.0)
        self.g_ii = _mg.leg_dc_gains(params)
        self._margins: _mg.LegMargins | None = None
        if st.k_i is not None:
            k_i = np.array(st.k_i)
        elif st.tuning == "paper":
            k_i = _mg.gains_from_hz(self.g_ii, st.paper_hz, st.paper_hz)
        else:
            f_in, f_out, self._margins = _mg.margins_tuning(
                params,
                st.sample_time,
                st.loop_delay_samples,
                st.amplifier_in_model,
                st.amp_cutoff_hz,
                st.gain_margin_db,
                st.phase_margin_deg,
            )
            k_i = _mg.gains_from_hz(self.g_ii, f_in, f_out)
        self.k_i = k_i
        self.k_p = np.array(st.k_p)
        self.bandwidth_hz = k_i * self.g_ii / (2 * np.pi)
        self._kiTs = k_i * st.sample_time
        self._u_min, self._u_max = np.array(st.u_min), np.array(st.u_max)
        self._use_p = bool(np.any(self.k_p))
        self.initial_output = np.full(6, st.V_bias)
        self.reset()

    @property
    def margins(self) -> _mg.LegMargins:
        """Per-leg margins of the gains in use (computed on first access for explicit/paper gains)."""
        if self._margins is None:
            st = self.settings
            self._margins = _mg.margins_for(
                self.params,
                st.sample_time,
                self.k_i,
                self.k_p,
                st.loop_delay_samples,
                st.amplifier_in_model,
                st.amp_cutoff_hz,
            )
        return self._margins

    def reset(self) -> None:
        """Home: u = V_bias, no previous error."""
        self._u = self.initial_output.copy()
        self._e_prev = np.zeros(6)

    def step(self, reference_pose: Any, measured_pose: Any) -> np.ndarray:
        """r(t_k), q_meas(t_k) (task space, SI) → the six volts for [t_k, t_k+1)."""
        r = np.asarray(reference_pose, dtype=float)
        q = np.asarray(measured_pose, dtype=float)
        for name, v in (("reference_pose", r), ("measured_pose", q)):
            if v.shape != (6,) or not np.all(np.isfinite(v)):
                raise ValueError(f"PID.step: {name} must be 6 finite numbers, got {v.tolist()!r}")
        e = self.legs.T @ (r - q)
        u = self._u + self._kiTs * e
        if self._use_p:
            u += self.k_p * (e - self._e_prev)
        self._e_prev = e
        self._u = np.clip(u, self._u_min, self._u_max)
        return self._u.copy()

    def snapshot(self) -> dict[str, np.ndarray]:
        """``{"u": u(k−1), "e": e(k−1)}`` (copies)."""
        return {"u": self._u.copy(), "e": self._e_prev.copy()}

    @staticmethod
    def check_snapshot(state: dict[str, np.ndarray]) -> None:
        """Refuse a snapshot the PID cannot continue from (docs/interfaces.md §5): u and e finite."""
        u, e = np.asarray(state["u"], float), np.asarray(state["e"], float)
        for i in range(6):
            if not (np.isfinite(u[i]) and np.isfinite(e[i])):
                raise ValueError(f"PID state: u and e must be finite (leg {i + 1})")

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Back to a :meth:`snapshot`."""
        self.check_snapshot(state)
        self._u = np.array(state["u"], float)
        self._e_prev = np.array(state["e"], float)
