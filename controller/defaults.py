"""The controllers' entries of the parameter file, as records (docs/model.md §5).

The file's ``[dmpc]`` and ``[pid]`` sections are the controllers' defaults: the DMPC's
horizons, weights, move bounds and Kalman filter noise levels, the loop's sample time,
and the PID's tuning margins. ``DMPCDefaults.of(params)`` reads them from a
:class:`plant_model.parameters.StageParameters` (the plant's sections it reads through
their own records, ``params.actuator`` …). ``harness_preview_samples``, also in
``[dmpc]``, is the harness's (``harness.policy``). ``[tracking]`` holds the DMPC's
tracking extensions (docs/tracking.md): reference feedforward, per-axis weights and the
learning layer's gain, filter and largest period.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..plant_model.parameters import SectionRecord

__all__ = ["DMPCDefaults", "PIDDefaults", "TrackingDefaults"]


@dataclass(frozen=True)
class DMPCDefaults(SectionRecord):
    """``[dmpc]``: Ts (s), horizons Np, Nc, move weight r_w, |Δu| per sample (V, legs 1-3
    and 4-6), the leg-space ``output_scale`` (1/m, docs/interfaces.md §3), the Kalman
    filter's noise levels (docs/model.md §5) and OSQP's iteration budget per step
    ``qp_max_iter`` (docs/worst-case.md §2)."""

    sample_time: float
    Np: int
    Nc: int
    r_w: float
    du_max_in: float
    du_max_out: float
    output_scale: float
    kf_process_std: float
    kf_measurement_std: float
    kf_state_std: float
    qp_max_iter: int

    @property
    def du_max(self) -> tuple[float, ...]:
        """Per-leg DMPC move bound |Δu|, V per sample."""
        return (self.du_max_in,) * 3 + (self.du_max_out,) * 3


@dataclass(frozen=True)
class PIDDefaults(SectionRecord):
    """``[pid]``: the margins tuning's minimum phase (deg) and gain (dB) margins, and the
    paper tuning's integral bandwidth (Hz), docs/model.md §5 "PID baseline"."""

    pid_phase_margin_deg: float
    pid_gain_margin_db: float
    pid_paper_hz: float


@dataclass(frozen=True)
class TrackingDefaults(SectionRecord):
    """``[tracking]`` (docs/tracking.md): reference feedforward on/off (§1), the tracking
    weight per pose axis (§2), the learning layer's gain γ, Q-filter half-width (samples)
    and the largest period the native DMPC's memory holds (samples, §3)."""

    tracking_feedforward: bool
    tracking_weights: tuple[float, ...]
    learning_gain: float
    learning_q_halfwidth: int
    learning_period_max: int
