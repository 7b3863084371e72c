"""The fit report's numbers: parameters, modes, static leg gains, loop width, residuals, FRFs.

Everything here is computed from a :class:`~.fit.FitResult` with the plant library (SI);
:mod:`harness.fit_report` formats it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..bouc_wen import BoucWenCoefficients, loop_width
from ..dynamics import StageDynamics
from ..kinematics import leg_matrix
from ..linear_model import linear_model
from ..parameters import StageParameters
from ..sensors import misalignment_matrix
from .fit import FitResult
from .forward import predict
from .records import Record
from .selection import GAINS, MIN_MODE_SENSITIVITY, NYQUIST_FRACTION, mode_sensitivity

__all__ = [
    "ParameterRow",
    "ModeRow",
    "RecordResidual",
    "parameter_rows",
    "mode_rows",
    "static_leg_gains",
    "loop_width_pct",
    "record_residuals",
    "leg_frf",
    "model_leg_frf",
]


@dataclass(frozen=True)
class ParameterRow:
    name: str  # a file entry, or a channel of one (k_amp_2, creep_weight_1)
    prior: float
    fitted: float
    rel_std: float | None  # 1σ, relative; None when kept
    status: str  # "fitted" or "kept: why"


@dataclass(frozen=True)
class ModeRow:
    prior_hz: float
    fitted_hz: float
    observed: bool  # below 0.95 × the data's Nyquist frequency
    moved_by: tuple[str, ...]  # fitted entries it depends on (∂ln f/∂ln θ ≥ 5 %)


@dataclass(frozen=True)
class RecordResidual:
    name: str
    predicted: np.ndarray  # samples × 6, measured pose the fitted model predicts
    rms: np.ndarray  # per axis, SI
    sigma: np.ndarray  # the record's sensor noise per axis, SI
    span: np.ndarray  # peak-to-peak of the measured pose per axis, SI


def _value(v: dict, name: str) -> float:
    for vector in ("k_amp", "creep_weight"):
        if name.startswith(vector + "_"):
            return float(v[vector][int(name.rsplit("_", 1)[1]) - 1])
    return float(v[name])


def parameter_rows(result: FitResult) -> list[ParameterRow]:
    """One row per fitted or kept entry (channels of vectors on their own)."""
    sel = result.selection
    prior, fitted = result.prior.value_dict(), result.params.value_dict()
    rows = [ParameterRow(n, _value(prior, n), _value(fitted, n), result.rel_std.get(n), "fitted") for n in sel.names]
    rows += [ParameterRow(n, _value(prior, n), _value(fitted, n), None, f"kept: {why}") for n, why in sel.kept.items()]
    first = ["k_t", "k_ja", "k_c_in", "k_c_out", "zeta", "bw_alpha", "bw_beta", "bw_gamma"]
    order = {n: i for i, n in enumerate(first)}
    order.update({g: 10 + i for i, g in enumerate(GAINS)})
    return sorted(rows, key=lambda r: (order.get(r.name, 20), r.name))


def mode_rows(result: FitResult) -> list[ModeRow]:
    """Prior and fitted modes, whether the data observe them, which fitted entries move them."""
    prior = StageDynamics(result.prior).mode_frequencies_hz
    fitted = StageDynamics(result.params).mode_frequencies_hz
    names = result.selection.structure()
    sens = mode_sensitivity(result.params, names)
    limit = NYQUIST_FRACTION * result.nyquist_hz
    return [
        ModeRow(
            float(p),
            float(f),
            bool(f < limit),
            tuple(n for n in names if n in sens and abs(sens[n][m]) >= MIN_MODE_SENSITIVITY),
        )
        for m, (p, f) in enumerate(zip(prior, fitted, strict=True))
    ]


def static_leg_gains(params: StageParameters) -> np.ndarray:
    """Each leg's own elongation per volt at DC (k_amp included; hysteresis and creep off), m/V."""
    return np.diag(leg_matrix(params) @ StageDynamics(params).static_gain).copy()


def loop_width_pct(params: StageParameters) -> float | None:
    """The Bouc-Wen 0 … 100 V loop's width (docs/model.md §4), percent; None with hysteresis off."""
    v = params.value_dict()
    if not v["hysteresis"]:
        return None
    c = BoucWenCoefficients(v["bw_alpha"], v["bw_beta"], v["bw_gamma"])
    return float(loop_width(c, v["V_min"], v["V_max"]))


def record_residuals(result: FitResult) -> list[RecordResidual]:
    """Per record: the fitted model's prediction and the RMS of measured − predicted per axis."""
    out = []
    for r in result.records:
        y = predict(result.params, r, result.delay, prior=result.prior)
        e = r.pose - y
        out.append(RecordResidual(r.name, y, np.sqrt((e**2).mean(axis=0)), r.sigma, np.ptp(r.pose, axis=0)))
    return out


def _single_leg_segments(r: Record) -> list[tuple[int, int, int]]:
    """(leg, start, stop): the whole record when one leg or several move together, else each leg's stretch."""
    active = np.abs(r.volts - r.volts[0]) > 0
    moving = np.flatnonzero(active.any(axis=0))
    if moving.size <= 1 or (active.sum(axis=1) > 1).any():
        return [(int(i), 0, r.n) for i in moving]
    out = []
    for i in moving:
        rows = np.flatnonzero(active[:, i])
        out.append((int(i), int(rows[0]), min(r.n, int(rows[-1]) + 200)))
    return out


def leg_frf(
    r: Record, pose: np.ndarray, params: StageParameters, share: float = 0.99
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Measured leg-space FRF estimates: (leg, frequencies Hz, δ_leg/V_leg complex) per leg.

    Per stretch of the record that drives the leg (:func:`_single_leg_segments`), the DFT ratio
    of the leg's elongation (T q) to its voltage at the bins where that leg carries ``share`` of
    the input power and the input is at least 1e-3 of its largest bin (a zippered multisine's
    own lines, a chirp's sweep); from 1 Hz to 0.95 × Nyquist.
    """
    T = leg_matrix(params)
    out = []
    for leg, a, b in _single_leg_segments(r):
        u = np.fft.rfft(r.volts[a:b] - r.volts[0], axis=0)
        y = np.fft.rfft((pose[a:b] - pose[a]) @ T.T, axis=0)
        f = np.fft.rfftfreq(b - a, r.step_s)
        power = np.abs(u) ** 2
        own = power[:, leg]
        keep = (own >= share * power.sum(axis=1)) & (own >= 1e-3 * own.max()) & (f >= 1.0)
        keep &= f <= NYQUIST_FRACTION * 0.5 / r.step_s
        out.append((leg, f[keep], y[keep, leg] / u[keep, leg]))
    return out


def model_leg_frf(params: StageParameters, f_hz: np.ndarray, step_s: float, delay: int) -> np.ndarray:
    """The linearised model's (hysteresis off) leg-space diagonal FRF δ_i/V_i at ``f_hz``: (f, 6) complex.

    The discrete model with amplifier and creep, the sensors' misalignment and the input delay.
    """
    lm = linear_model(params, step_s=step_s, with_amplifier=bool(params.value_dict()["amplifier"]), with_creep=True)
    d = lm.discrete
    mis = misalignment_matrix(params)
    T = leg_matrix(params)
    C = T @ mis @ d.C[:6]
    z = np.exp(2j * math.pi * np.asarray(f_hz) * step_s)
    out = np.empty((z.size, 6), dtype=complex)
    eye = np.eye(d.A.shape[0])
    for k, zk in enumerate(z):
        G = C @ np.linalg.solve(zk * eye - d.A, d.B)
        out[k] = np.diag(G) * zk ** (-delay)
    return out
