"""Controller settings: frozen, validated records built from the parameter file.

Spec docs/model.md §5 (DMPC defaults, PID tunings), docs/interfaces.md §1 (sample time, loop
timing), §2 (preview), §3 (``output_scale``). Every default comes from the parameter
file: the controllers' sections through :mod:`controller.defaults`, the plant's voltage
range and amplifier through its records; ``from_parameters(params, **overrides)``
replaces fields by name and rejects unknown names (like osqp's ``update_settings``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from ..plant_model.parameters import StageParameters
from .defaults import DMPCDefaults, PIDDefaults, TrackingDefaults
from .learning import LEARN_M_MAX

__all__ = ["DMPCSettings", "PIDSettings", "SettingsError"]


class SettingsError(ValueError):
    """A controller setting is invalid; the message names the field and its value."""


def _finite(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise SettingsError(f"setting {name!r} must be a finite number, got {v!r}")
    return float(v)


def _positive(name: str, v: Any) -> float:
    x = _finite(name, v)
    if not x > 0:
        raise SettingsError(f"setting {name!r} must be > 0, got {v!r}")
    return x


def _nonneg(name: str, v: Any) -> float:
    x = _finite(name, v)
    if not x >= 0:
        raise SettingsError(f"setting {name!r} must be >= 0, got {v!r}")
    return x


def _int(name: str, v: Any, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise SettingsError(f"setting {name!r} must be an integer >= {minimum}, got {v!r}")
    return int(v)


def _bool(name: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise SettingsError(f"setting {name!r} must be true or false, got {v!r}")
    return v


def _vec6(name: str, v: Any, check=_finite) -> tuple[float, ...]:
    if isinstance(v, int | float) and not isinstance(v, bool):
        v = (v,) * 6
    try:
        items = tuple(v)
    except TypeError:
        raise SettingsError(f"setting {name!r} must be 6 numbers, got {v!r}") from None
    if len(items) != 6:
        raise SettingsError(f"setting {name!r} must be 6 numbers, got {v!r}")
    return tuple(check(name, x) for x in items)


def _apply(obj: Any, overrides: dict[str, Any]) -> Any:
    names = {f.name for f in fields(obj)}
    unknown = [k for k in overrides if k not in names]
    if unknown:
        raise SettingsError(f"unrecognized setting(s) {unknown} for {type(obj).__name__}")
    return replace(obj, **overrides)


@dataclass(frozen=True)
class DMPCSettings:
    """Settings of the DMPC (docs/model.md §5; docs/interfaces.md §1-§3, §5).

    Attributes
    ----------
    sample_time : float
        Ts, s: the design model's ZOH step and the only communication step accepted.
    Np, Nc : int
        Prediction and control horizons (samples), Nc <= Np.
    r_w : float
        Move weight of ``J = (R_s - Y)^T (R_s - Y) + r_w ΔU^T ΔU`` (µm/V scaling).
    u_min, u_max : tuple of 6 float
        Absolute voltage bounds, V.
    du_max : tuple of 6 float
        ``|Δu|`` bound per sample, V.
    preview_samples : int
        L: the reference given at sample k is r(t_k + L Ts) (docs/interfaces.md §2).
    loop_delay_samples : int
        Extra input delay put into the design model (and the observer), samples.
    output_scale : float
        Leg-space outputs are ``output_scale * T q`` inside (1e6: µm, docs/interfaces.md §3).
    amplifier_in_model : bool
        Include the amplifier's first-order low-pass in the design model.
    amp_cutoff_hz : float
        Its cut-off.
    kf_process_std, kf_measurement_std, kf_state_std : float
        Kalman filter noise levels: disturbance random walk (V per sample), leg-space
        measurement (µm), model states (scaled units).
    eps_abs, eps_rel, max_iter, check_termination, polish, rho, adaptive_rho,
    adaptive_rho_interval : OSQP options (``polish`` maps to OSQP's ``polishing``).
        ``max_iter`` is the iteration budget of one step (the parameter file's
        ``qp_max_iter``): when it runs out the step's status is 2 and the last iterate's
        first move, clipped to the bounds, is applied (docs/worst-case.md §2).
    force_qp : bool
        Solve the QP at every step even when the unconstrained optimum is feasible
        (benchmarks, cross-checks).
    reference_feedforward : bool
        Reference feedforward over the horizon (docs/tracking.md §1).
    tracking_weights : tuple of 6 float
        Tracking weight per pose axis (x, y, α, θx, θy, z), >= 0 (docs/tracking.md §2).
    learning_period : int
        Learning across periods: the reference's period in samples, 0 = off; else it must
        exceed ``preview_samples + learning_q_halfwidth`` (docs/tracking.md §3).
    learning_gain : float
        The learning gain γ, 0 < γ < 2.
    learning_q_halfwidth : int
        Half-width m of the zero-phase Q filter (a Hann window of 2m + 1 taps), samples.
    """

    sample_time: float
    Np: int
    Nc: int
    r_w: float
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    du_max: tuple[float, ...]
    V_bias: float
    preview_samples: int = 0
    loop_delay_samples: int = 0
    output_scale: float = 1e6
    amplifier_in_model: bool = True
    amp_cutoff_hz: float = 4000.0
    kf_process_std: float = 1e-3
    kf_measurement_std: float = 5e-3
    kf_state_std: float = 1e-6
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 400
    check_termination: int = 5
    polish: bool = False
    rho: float = 0.1
    adaptive_rho: bool = True
    adaptive_rho_interval: int = 25
    force_qp: bool = False
    reference_feedforward: bool = True
    tracking_weights: tuple[float, ...] = (1.0,) * 6
    learning_period: int = 0
    learning_gain: float = 0.8
    learning_q_halfwidth: int = 10

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "sample_time", _positive("sample_time", self.sample_time))
        s(self, "Np", _int("Np", self.Np, 1))
        s(self, "Nc", _int("Nc", self.Nc, 1))
        if self.Nc > self.Np:
            raise SettingsError(f"setting 'Nc' = {self.Nc} must not exceed 'Np' = {self.Np}")
        s(self, "r_w", _positive("r_w", self.r_w))
        s(self, "u_min", _vec6("u_min", self.u_min))
        s(self, "u_max", _vec6("u_max", self.u_max))
        s(self, "du_max", _vec6("du_max", self.du_max, _positive))
        s(self, "V_bias", _finite("V_bias", self.V_bias))
        for lo, hi in zip(self.u_min, self.u_max, strict=True):
            if not lo < hi:
                raise SettingsError(f"setting 'u_min' = {self.u_min!r} must lie below 'u_max' = {self.u_max!r}")
            if not lo <= self.V_bias <= hi:
                raise SettingsError(f"setting 'V_bias' = {self.V_bias!r} lies outside u_min..u_max")
        s(self, "preview_samples", _int("preview_samples", self.preview_samples, 0))
        if self.preview_samples > self.Np:
            raise SettingsError(f"setting 'preview_samples' = {self.preview_samples} must not exceed Np = {self.Np}")
        s(self, "loop_delay_samples", _int("loop_delay_samples", self.loop_delay_samples, 0))
        s(self, "output_scale", _positive("output_scale", self.output_scale))
        s(self, "amplifier_in_model", _bool("amplifier_in_model", self.amplifier_in_model))
        s(self, "amp_cutoff_hz", _positive("amp_cutoff_hz", self.amp_cutoff_hz))
        for name in ("kf_process_std", "kf_measurement_std", "kf_state_std", "eps_abs", "rho"):
            s(self, name, _positive(name, getattr(self, name)))
        s(self, "eps_rel", _nonneg("eps_rel", self.eps_rel))
        s(self, "max_iter", _int("max_iter", self.max_iter, 1))
        s(self, "check_termination", _int("check_termination", self.check_termination, 1))
        s(self, "adaptive_rho_interval", _int("adaptive_rho_interval", self.adaptive_rho_interval, 1))
        for name in ("polish", "adaptive_rho", "force_qp", "reference_feedforward"):
            s(self, name, _bool(name, getattr(self, name)))
        self._check_tracking()

    def _check_tracking(self) -> None:
        """The tracking extensions' fields (docs/tracking.md §1-§3)."""
        s = object.__setattr__
        s(self, "tracking_weights", _vec6("tracking_weights", self.tracking_weights, _nonneg))
        s(self, "learning_period", _int("learning_period", self.learning_period, 0))
        s(self, "learning_q_halfwidth", _int("learning_q_halfwidth", self.learning_q_halfwidth, 0))
        if self.learning_q_halfwidth > LEARN_M_MAX:
            raise SettingsError(
                f"setting 'learning_q_halfwidth' must lie in 0 … {LEARN_M_MAX}, got {self.learning_q_halfwidth!r}"
            )
        g = _positive("learning_gain", self.learning_gain)
        if not g < 2:
            raise SettingsError(f"setting 'learning_gain' must lie in (0, 2), got {self.learning_gain!r}")
        s(self, "learning_gain", g)
        n, need = self.learning_period, self.preview_samples + self.learning_q_halfwidth
        if n and n <= need:
            raise SettingsError(
                f"setting 'learning_period' = {n} must be 0 (off) or exceed preview_samples + "
                f"learning_q_halfwidth = {need}"
            )

    @classmethod
    def from_parameters(cls, params: StageParameters, **overrides: Any) -> DMPCSettings:
        """Defaults from the parameter file's [dmpc] section, then ``overrides`` by name."""
        d, act, trk = DMPCDefaults.of(params), params.actuator, TrackingDefaults.of(params)
        base = cls(
            sample_time=d.sample_time,
            Np=d.Np,
            Nc=d.Nc,
            r_w=d.r_w,
            u_min=(act.V_min,) * 6,
            u_max=(act.V_max,) * 6,
            du_max=d.du_max,
            V_bias=act.V_bias,
            output_scale=d.output_scale,
            amplifier_in_model=params.realism.amplifier,
            amp_cutoff_hz=params.amplifier.amp_cutoff_hz,
            kf_process_std=d.kf_process_std,
            kf_measurement_std=d.kf_measurement_std,
            kf_state_std=d.kf_state_std,
            max_iter=d.qp_max_iter,
            reference_feedforward=trk.tracking_feedforward,
            tracking_weights=trk.tracking_weights,
            learning_gain=trk.learning_gain,
            learning_q_halfwidth=trk.learning_q_halfwidth,
        )
        return _apply(base, overrides)

    def osqp_options(self) -> dict[str, Any]:
        """The options handed to ``osqp.OSQP.setup`` (deterministic: no time-based rho)."""
        return {
            "eps_abs": self.eps_abs,
            "eps_rel": self.eps_rel,
            "max_iter": self.max_iter,
            "check_termination": self.check_termination,
            "polishing": self.polish,
            "rho": self.rho,
            "adaptive_rho": self.adaptive_rho,
            "adaptive_rho_interval": self.adaptive_rho_interval,
            "warm_starting": True,
            "verbose": False,
        }


TUNINGS = ("margins", "paper")


@dataclass(frozen=True)
class PIDSettings:
    """Settings of the leg-space PI(D) baseline (docs/model.md §5, "PID baseline").

    Attributes
    ----------
    sample_time : float
        Ts, s.
    tuning : str
        ``"margins"`` (default: highest integral gains with the margins below, one for
        legs 1-3, one for legs 4-6) or ``"paper"`` (``paper_hz`` on every leg).
    loop_delay_samples : int
        Extra samples of delay in the loop the PID is tuned for (Jacobi coupling: 1).
    k_i : tuple of 6 float or None
        Explicit integral gains, V/(m s); overrides ``tuning``.
    k_p : tuple of 6 float
        Optional proportional gains on the leg error, V/m (default 0: integral-only).
    phase_margin_deg, gain_margin_db : float
        Margins the ``margins`` tuning must keep (loop broken at one leg, five closed).
    paper_hz : float
        Integral bandwidth of the ``paper`` tuning.
    amplifier_in_model : bool
        Include the amplifier low-pass in the model used for the margins.
    u_min, u_max : tuple of 6 float
        Output clip, V.
    """

    sample_time: float
    V_bias: float
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    tuning: str = "margins"
    loop_delay_samples: int = 0
    k_i: tuple[float, ...] | None = None
    k_p: tuple[float, ...] = (0.0,) * 6
    phase_margin_deg: float = 45.0
    gain_margin_db: float = 6.0
    paper_hz: float = 25.0
    amplifier_in_model: bool = True
    amp_cutoff_hz: float = 4000.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "sample_time", _positive("sample_time", self.sample_time))
        s(self, "V_bias", _finite("V_bias", self.V_bias))
        s(self, "u_min", _vec6("u_min", self.u_min))
        s(self, "u_max", _vec6("u_max", self.u_max))
        for lo, hi in zip(self.u_min, self.u_max, strict=True):
            if not lo < hi or not lo <= self.V_bias <= hi:
                raise SettingsError(f"settings 'u_min' = {self.u_min!r} / 'u_max' = {self.u_max!r} invalid")
        if self.tuning not in TUNINGS:
            raise SettingsError(f"setting 'tuning' must be one of {TUNINGS}, got {self.tuning!r}")
        s(self, "loop_delay_samples", _int("loop_delay_samples", self.loop_delay_samples, 0))
        if self.k_i is not None:
            s(self, "k_i", _vec6("k_i", self.k_i, _nonneg))
        s(self, "k_p", _vec6("k_p", self.k_p, _nonneg))
        s(self, "phase_margin_deg", _positive("phase_margin_deg", self.phase_margin_deg))
        s(self, "gain_margin_db", _positive("gain_margin_db", self.gain_margin_db))
        s(self, "paper_hz", _positive("paper_hz", self.paper_hz))
        s(self, "amplifier_in_model", _bool("amplifier_in_model", self.amplifier_in_model))
        s(self, "amp_cutoff_hz", _positive("amp_cutoff_hz", self.amp_cutoff_hz))

    @classmethod
    def from_parameters(cls, params: StageParameters, **overrides: Any) -> PIDSettings:
        """Defaults from the parameter file's [pid]/[dmpc] sections, then ``overrides``."""
        pid, act = PIDDefaults.of(params), params.actuator
        base = cls(
            sample_time=DMPCDefaults.of(params).sample_time,
            V_bias=act.V_bias,
            u_min=(act.V_min,) * 6,
            u_max=(act.V_max,) * 6,
            phase_margin_deg=pid.pid_phase_margin_deg,
            gain_margin_db=pid.pid_gain_margin_db,
            paper_hz=pid.pid_paper_hz,
            amplifier_in_model=params.realism.amplifier,
            amp_cutoff_hz=params.amplifier.amp_cutoff_hz,
        )
        return _apply(base, overrides)
