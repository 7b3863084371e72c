"""The fit's forward model: the plant's measured pose for recorded voltages, as per-leg bases.

The same model as :class:`~plant_model.plant.StagePlant` with noise and quantisation off
(docs/model.md §2, §4), arranged so that the fitted entries enter cheaply:

1. **amplifier** (:class:`~plant_model.amplifier.Amplifier`; low-pass, slew limit, clip,
   given): the PEA voltage at every internal sub-step's end (``n = ceil(step /
   max_substep_s)`` sub-steps per sample, the command held) — fixed per record;
2. **hysteresis** (:func:`~plant_model.bouc_wen.advance_h`, exact along each monotone
   sub-step, κ and h_0 from :mod:`~plant_model.bouc_wen`): the drive
   ``u = κ[(V − V_b) − (h − h_0)]`` per leg, held over each sub-step as the plant holds it
   (the average of its start and end values with the amplifier on, the end value without);
3. **structure and creep**, linear: in the modes of (K, M) (M-normalised Φ, modal damping
   ζ) each mode is ``1/(s² + 2ζωs + ω²)``, split into the first-order terms of its poles
   λ, λ̄; a creep lag ``1/(τs + 1)`` in front of it adds the pole μ = −1/τ. Each
   first-order term is discretised exactly for the held drive (``x⁺ = e^(p dt) x +
   (e^(p dt) − 1)/p · u``, one ``scipy.signal.lfilter`` over all legs per pole), and the
   partial-fraction residues combine them: the exact ZOH of the plant's LTI block;
4. **sensors**: the fixed misalignment ``I + E`` (given).

The pose is linear in the per-leg gains ``k_amp_i`` and bilinear in ``k_amp_i · w_l`` (the
creep weights), so the model is returned as *bases*: ``bases[i, 0]`` the measured pose
for leg i's drive through the structure alone with unit k_amp, ``bases[i, l]`` the same
through creep lag l with unit weight; the prediction is
``Σ_i k_amp_i (bases[i, 0] + Σ_l w_l bases[i, l])``. The model is time-invariant and
starts at rest, so an input delay of D samples shifts the bases by D rows (:func:`shifted`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

from ..amplifier import Amplifier
from ..bouc_wen import BoucWenCoefficients, advance_h, initial_state, loop_gain
from ..dynamics import StageDynamics
from ..parameters import StageParameters
from ..plant import substep_count
from ..sensors import misalignment_matrix
from .records import Record

__all__ = ["PeaPath", "Modal", "modal_structure", "hysteretic_drive", "record_bases", "shifted", "predict"]


@dataclass(frozen=True)
class PeaPath:
    """The amplifier's output at each sub-step's end (M = N·n rows × 6, V) for one record."""

    v_end: np.ndarray
    substeps: int
    dt: float
    averaged: bool  # the drive held over a sub-step is the average of its ends (amplifier on)

    @classmethod
    def of(cls, record: Record, prior: StageParameters) -> PeaPath:
        v = prior.value_dict()
        n = substep_count(record.step_s, v["max_substep_s"])
        dt = record.step_s / n
        cmd = np.clip(np.repeat(record.volts, n, axis=0), v["V_min"], v["V_max"])
        if not v["amplifier"]:
            return cls(cmd, n, dt, False)
        a = math.exp(-2.0 * math.pi * v["amp_cutoff_hz"] * dt)
        lp = scipy.signal.lfilter([1.0 - a], [1.0, -a], cmd, axis=0, zi=np.full((1, 6), a * v["V_bias"]))[0]
        slew = np.array([v["slew_rate_in"]] * 3 + [v["slew_rate_out"]] * 3) * dt
        steps = np.abs(np.diff(np.vstack([np.full(6, v["V_bias"]), lp]), axis=0))
        if np.all(steps <= slew):  # the slew limit never acts: the output is the low-pass
            return cls(np.clip(lp, v["V_min"], v["V_max"]), n, dt, True)
        return cls(_slew_limited(lp, slew, v["V_bias"], Amplifier(prior)), n, dt, True)


def _slew_limited(lp: np.ndarray, slew: np.ndarray, v_bias: float, amp: Amplifier) -> np.ndarray:
    """The amplifiers' output per sub-step where the slew limit acts (the channel law of
    plant_model.amplifier: low-pass ``lp`` of the clipped command, slew-limited, clipped)."""
    out = np.empty_like(lp)
    v = np.full(lp.shape[1], v_bias)
    for j, target in enumerate(lp):
        v = np.clip(v + np.clip(target - v, -slew, slew), amp.v_min, amp.v_max)
        out[j] = v
    return out


def _h_path(v_end: np.ndarray, v_start: float, h_start: float, c: BoucWenCoefficients) -> np.ndarray:
    """Bouc-Wen h at each sub-step's end along one leg's voltage path (exact, docs/model.md §4)."""
    dv = np.diff(np.concatenate([[v_start], v_end]))
    moves = np.flatnonzero(dv)
    values = np.empty(moves.size + 1)
    values[0] = h = h_start
    for j, d in enumerate(dv[moves].tolist(), start=1):
        h = advance_h(h, d, c)
        values[j] = h
    index = np.zeros(v_end.size, dtype=np.int64)
    index[moves] = 1
    return values[np.cumsum(index)]


def hysteretic_drive(path: PeaPath, prior: StageParameters, bw: tuple[float, float, float] | None) -> np.ndarray:
    """The drive held over each sub-step (6 legs × M, V-equivalent); ``bw`` None: hysteresis off."""
    v = prior.value_dict()
    vb = v["V_bias"]
    if bw is None:
        u = path.v_end - vb
    else:
        c = BoucWenCoefficients(*bw)
        kappa, h0 = loop_gain(c, v["V_min"], v["V_max"]), initial_state(c, v["V_min"], vb)
        h = np.column_stack([_h_path(path.v_end[:, i], vb, h0, c) for i in range(6)])
        u = kappa * ((path.v_end - vb) - (h - h0))
    if path.averaged:
        u = 0.5 * (np.vstack([np.zeros((1, 6)), u[:-1]]) + u)
    return np.ascontiguousarray(u.T)


@dataclass(frozen=True)
class Modal:
    """The structure in its modes: poles λ (Im > 0), shapes Φ, modal force per unit drive γ (modes × legs)."""

    lam: np.ndarray
    phi: np.ndarray
    gamma: np.ndarray

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.abs(self.lam) / (2 * math.pi)


def modal_structure(params: StageParameters) -> Modal:
    """Modes of (K, M) with the PEAs in, damping ζ, and the force of each leg per volt at unit k_amp."""
    unit = params.with_values(k_amp=(1.0,) * 6)
    dyn = StageDynamics(unit, with_peas=True)
    w = 2 * math.pi * dyn.mode_frequencies_hz
    zeta = unit.value_dict()["zeta"]
    lam = w * (-zeta + 1j * math.sqrt(1.0 - zeta * zeta))
    gamma = dyn.mode_shapes.T @ dyn.T.T @ dyn.input_gain
    return Modal(lam, dyn.mode_shapes, gamma)


def _zoh_filter(pole: complex | float, dt: float, drive: np.ndarray) -> np.ndarray:
    """The first-order term ``1/(s − p)`` for a drive held per sub-step; row k: the state at its end."""
    a = np.exp(pole * dt)
    b = np.expm1(pole * dt) / pole
    return scipy.signal.lfilter([b], [1.0, -a], drive, axis=1)


def _residues(lam: np.ndarray, mu: np.ndarray, weights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Partial fractions of each basis: ``g[b, m]`` at λ_m (λ̄_m: its conjugate), ``s[b, m, l]`` at μ_l.

    Basis 0: ``1/((s − λ)(s − λ̄))``; basis 1 + l: that times the lag ``(−μ_l)/(s − μ_l)``;
    with ``weights``, one basis: the first plus the lags weighted.
    """
    two_im = lam - np.conj(lam)
    g0 = 1.0 / two_im
    rho = -mu[None, :] / (two_im[:, None] * (lam[:, None] - mu[None, :]))  # [mode, lag]
    sig = np.real(-mu[None, :] / ((mu[None, :] - lam[:, None]) * (mu[None, :] - np.conj(lam)[:, None])))
    if weights is not None:
        w = np.asarray(weights, dtype=float)
        return (g0 + rho @ w)[None, :], (sig * w[None, :])[None]
    g = np.vstack([g0[None, :], rho.T])
    s = np.zeros((1 + mu.size, lam.size, mu.size))
    for li in range(mu.size):
        s[1 + li, :, li] = sig[:, li]
    return g, s


def record_bases(
    modal: Modal,
    drive: np.ndarray,
    path: PeaPath,
    creep_tau: tuple[float, ...],
    mis: np.ndarray,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """``bases[leg, 0 | 1 + lag, axis, sample]`` (module docstring); sample 0 is home.

    With ``weights`` (the creep weights) the bases of each leg are summed with them:
    ``out[leg, axis, sample]``, the pose for that leg's drive at unit k_amp. Each leg's
    bases are one product of the coefficients with the filtered drives
    ``[Re f_m; Im f_m; lag_l]`` (modes m, lags l).
    """
    n = path.substeps
    idx = np.arange(n - 1, drive.shape[1], n)[:-1]  # the pose at sample j ≥ 1: the state after j·n sub-steps
    mu = np.array([-1.0 / t for t in creep_tau])
    nm, nl = modal.lam.size, mu.size
    filtered = np.zeros((6, 2 * nm + nl, idx.size + 1))  # column 0: home, before the first step
    for m, lam in enumerate(modal.lam):
        f_m = _zoh_filter(lam, path.dt, drive)[:, idx]  # legs × samples
        filtered[:, m, 1:], filtered[:, nm + m, 1:] = f_m.real, f_m.imag
    for li, m_l in enumerate(mu):
        filtered[:, 2 * nm + li, 1:] = _zoh_filter(m_l, path.dt, drive)[:, idx]
    g, s = _residues(modal.lam, mu, weights)
    nb = g.shape[0]
    out = np.empty((6, nb, 6, idx.size + 1))
    for leg in range(6):
        c = mis @ (modal.phi * modal.gamma[:, leg][None, :])  # [axis, mode]
        coef = np.concatenate(
            [2.0 * g.real[:, None, :] * c[None], -2.0 * g.imag[:, None, :] * c[None], np.matmul(c[None], s)], axis=2
        )
        np.matmul(coef.reshape(nb * 6, -1), filtered[leg], out=out[leg].reshape(nb * 6, -1))
    return out[:, 0] if weights is not None else out


def shifted(bases: np.ndarray, delay: int) -> np.ndarray:
    """The bases for an input delay of ``delay`` samples (home before it)."""
    if delay <= 0:
        return bases
    out = np.zeros_like(bases)
    out[..., delay:] = bases[..., :-delay]
    return out


def combine(bases: np.ndarray, k_amp: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The predicted pose (samples × 6): ``Σ_i k_amp_i (bases[i, 0] + Σ_l w_l bases[i, l])``."""
    coef = np.concatenate([[1.0], np.asarray(weights, dtype=float)])
    per_leg = np.einsum("l,ilat->iat", coef, bases)
    return np.einsum("i,iat->ta", np.asarray(k_amp, dtype=float), per_leg)


def predict(
    params: StageParameters, record: Record, delay: int = 0, prior: StageParameters | None = None
) -> np.ndarray:
    """The measured pose (noise and quantisation off) ``params`` predict for ``record``'s voltages."""
    v = params.value_dict()
    base = params if prior is None else prior
    path = PeaPath.of(record, base)
    bw = (v["bw_alpha"], v["bw_beta"], v["bw_gamma"]) if v["hysteresis"] else None
    drive = hysteretic_drive(path, base, bw)
    tau = tuple(v["creep_tau"]) if v["creep"] else ()
    bases = record_bases(modal_structure(params), drive, path, tau, misalignment_matrix(base))
    w = np.asarray(v["creep_weight"] if v["creep"] else (), dtype=float)
    return combine(shifted(bases, delay), np.asarray(v["k_amp"]), w)
