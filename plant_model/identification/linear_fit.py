"""The linear part, fitted in the frequency domain: stiffness entries and ζ (docs/model.md §2).

Criterion: over every record and every DFT bin of the band ``BAND_LOW_HZ … 0.95 f_Nyquist``
of that record, the DFT of the measured pose against the DFT of the model's pose, each axis
weighted by the record's sensor noise σ (so a bin of pure noise has unit variance):

    r = W [ DFT(y_meas) − Σ_i k_amp_i DFT(q_i(θ)) ]   (real and imaginary parts)

where ``q_i(θ)`` is the exact time-domain response to leg i's recorded drive
(:mod:`.forward`: hysteresis and creep with their current values, the input delay, the
transients from rest), so neither the transients nor the hysteretic drive leak into the
bins. θ are the logarithms of the entries relative to their current values; the gains
k_amp enter linearly and are projected out (variable projection: for every θ the best
gains by linear least squares), so ``scipy.optimize.least_squares`` sees only θ. The band
leaves out the low frequencies, where a hysteresis or creep still being fitted would
bias the structure, and the bins next to Nyquist.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..parameters import StageParameters
from ..sensors import misalignment_matrix
from .forward import PeaPath, modal_structure, record_bases, shifted
from .records import Record
from .selection import NYQUIST_FRACTION

__all__ = [
    "BAND_LOW_HZ",
    "MIN_BAND_FRACTION",
    "StructureProblem",
    "StructureFit",
    "band_fraction",
    "fit_structure",
    "scan_delay_frequency",
]

BAND_LOW_HZ = 50.0
MIN_BAND_FRACTION = 0.05  # of a record's voltage variance in the band, for it to enter this fit
ZETA_MAX = 0.5


def band_fraction(r: Record) -> float:
    """The share of the record's voltage variance (mean over the driven legs) inside the band."""
    u = r.volts - r.volts.mean(axis=0)
    power = np.abs(np.fft.rfft(u, axis=0)) ** 2
    f = np.fft.rfftfreq(r.n, r.step_s)
    band = (f >= BAND_LOW_HZ) & (f <= NYQUIST_FRACTION * 0.5 / r.step_s)
    total = power[1:].sum(axis=0)
    driven = total > 0
    return float((power[band].sum(axis=0)[driven] / total[driven]).mean()) if driven.any() else 0.0


@dataclass(frozen=True)
class StructureFit:
    """The fitted entries (values), their 1σ (relative), the residual's RMS per noise σ, evaluations."""

    values: dict[str, float]
    rel_std: dict[str, float]
    k_amp: np.ndarray
    noise_ratio: float
    nfev: int
    at_bound: tuple[str, ...] = ()  # entries that ended on a bound of the search (×0.2 … ×5, ζ ≤ 0.5)


class StructureProblem:
    """The criterion of the module docstring for the entries ``names`` around ``params``."""

    def __init__(
        self,
        records: Sequence[Record],
        paths: Sequence[PeaPath],
        drives: Sequence[np.ndarray],
        params: StageParameters,
        names: Sequence[str],
        delay: int,
        free_legs: Sequence[int],
        band_high_hz: float | None = None,
    ) -> None:
        self.records, self.paths, self.drives = list(records), list(paths), list(drives)
        self.band_high_hz = band_high_hz
        self.params, self.names, self.delay = params, list(names), int(delay)
        v = params.value_dict()
        self.ref = np.array([v[n] for n in self.names], dtype=float)
        self.k_amp = np.asarray(v["k_amp"], dtype=float)
        self.free = list(free_legs)
        self.tau = tuple(v["creep_tau"]) if v["creep"] else ()
        self.weights = np.asarray(v["creep_weight"], dtype=float) if v["creep"] else np.zeros(0)
        self.mis = misalignment_matrix(params)
        self._key: bytes | None = None
        self._q: list[np.ndarray] = []
        self.bands = [self._band(r) for r in self.records]
        self.y = np.concatenate([self._dft(r.pose.T, r, b) for r, b in zip(self.records, self.bands, strict=True)])
        if self.y.size == 0:
            raise ValueError(f"no DFT bin in {BAND_LOW_HZ:g} Hz … {NYQUIST_FRACTION:g} × Nyquist in any record")

    def _band(self, r: Record) -> np.ndarray:
        f = np.fft.rfftfreq(r.n, r.step_s)
        high = NYQUIST_FRACTION * 0.5 / r.step_s
        if self.band_high_hz is not None:
            high = min(high, self.band_high_hz)
        return np.flatnonzero((f >= BAND_LOW_HZ) & (f <= high))

    @staticmethod
    def _dft(x: np.ndarray, r: Record, band: np.ndarray) -> np.ndarray:
        """Weighted, normalised DFT over the band of ``x[..., axis, sample]``, flattened (axis, bin)."""
        f = np.fft.rfft(x / r.sigma[:, None], axis=-1)[..., band] / math.sqrt(r.n)
        return f.reshape(*x.shape[:-2], -1)

    def params_at(self, x: np.ndarray) -> StageParameters:
        return self.params.with_values(**{n: float(v) for n, v in zip(self.names, self.ref * np.exp(x), strict=True)})

    def design(self, x: np.ndarray) -> np.ndarray:
        """Columns: each leg's weighted DFT at unit k_amp (rows: record, axis, bin); bases cached for x."""
        key = np.asarray(x, dtype=float).tobytes()
        if key != self._key:
            modal = modal_structure(self.params_at(x))
            self._q = [
                record_bases(modal, drive, path, self.tau, self.mis, self.weights)
                for path, drive in zip(self.paths, self.drives, strict=True)
            ]
            self._key = key
        cols = [
            self._dft(shifted(q, self.delay), r, band).T
            for q, r, band in zip(self._q, self.records, self.bands, strict=True)
        ]
        return np.vstack(cols)

    def solve(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(residual, k_amp): the gains of ``free`` legs by linear least squares, the others held."""
        A = self.design(x)
        k = self.k_amp.copy()
        fixed = [i for i in range(6) if i not in self.free]
        b = self.y - A[:, fixed] @ k[fixed]
        if self.free:
            Af = A[:, self.free]
            k[self.free] = np.linalg.solve(np.real(Af.conj().T @ Af), np.real(Af.conj().T @ b))
        r = self.y - A @ k
        return np.concatenate([r.real, r.imag]), k

    def residual(self, x: np.ndarray) -> np.ndarray:
        return self.solve(x)[0]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(len(self.names), math.log(0.2))
        hi = np.full(len(self.names), math.log(5.0))
        if "zeta" in self.names:
            i = self.names.index("zeta")
            hi[i] = math.log(ZETA_MAX / self.ref[i])
        return lo, hi

    def jacobian(self, x: np.ndarray, step: float = 1e-4) -> np.ndarray:
        """Forward-difference Jacobian of :meth:`residual` (identifiability at the prior)."""
        r0 = self.residual(x)
        J = np.empty((r0.size, x.size))
        for j in range(x.size):
            xj = x.copy()
            xj[j] += step
            J[:, j] = (self.residual(xj) - r0) / step
        return J


def relative_std(J: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """1σ of each parameter from the Jacobian, ``scale`` the residual's variance (inf where singular)."""
    JtJ = J.T @ J
    try:
        cov = np.linalg.inv(JtJ) * scale
    except np.linalg.LinAlgError:
        return np.full(J.shape[1], np.inf)
    d = np.diag(cov)
    return np.where(d > 0, np.sqrt(np.abs(d)), np.inf)


def scan_delay_frequency(problem: StructureProblem, max_delay: int) -> tuple[int, np.ndarray]:
    """The input delay (samples) of least frequency-domain cost over 0 … ``max_delay``, and every cost.

    A delay is a phase ``e^(−jωDh)``: the time-domain cost is dominated by the low frequencies,
    where hysteresis and creep still being fitted hide a sample of delay. Before the structure
    is fitted the scan runs below half the first mode (``band_high_hz``), where the structure is
    quasi-static and a wrong mode frequency matters less than a sample of delay.
    """
    x = np.zeros(len(problem.names))
    costs = []
    for d in range(max_delay + 1):
        problem.delay = d
        r = problem.residual(x)
        costs.append(float(r @ r))
    best = int(np.argmin(costs))
    problem.delay = best
    return best, np.array(costs)


def fit_structure(problem: StructureProblem, tol: float = 1e-8) -> StructureFit:
    """least_squares over θ (module docstring), from the current values; ``tol``: its ftol and xtol."""
    x0 = np.zeros(len(problem.names))
    sol = scipy.optimize.least_squares(
        problem.residual, x0, bounds=problem.bounds(), x_scale="jac", diff_step=1e-5, xtol=tol, ftol=tol
    )
    m, n = sol.fun.size, sol.x.size
    s2 = float(sol.fun @ sol.fun) / max(m - n, 1)
    std = relative_std(sol.jac, s2)
    _, k_amp = problem.solve(sol.x)
    p = problem.params_at(sol.x).value_dict()
    lo, hi = problem.bounds()
    edge = np.isclose(sol.x, lo, atol=1e-6) | np.isclose(sol.x, hi, atol=1e-6)
    return StructureFit(
        values={name: float(p[name]) for name in problem.names},
        rel_std={name: float(s) for name, s in zip(problem.names, std, strict=True)},
        k_amp=k_amp,
        noise_ratio=math.sqrt(2.0 * s2),  # a bin of noise: variance 1/2 in each of Re, Im
        nfev=int(sol.nfev),
        at_bound=tuple(n for n, e in zip(problem.names, edge, strict=True) if e),
    )
