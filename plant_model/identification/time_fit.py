"""Hysteresis, creep and the gains, fitted in the time domain (docs/model.md §4); the input delay.

Criterion: every sample of every record, each axis weighted by the record's sensor noise σ:

    r = W [ y_meas − Σ_i k_amp_i (q_i0(bw) + Σ_l w_l q_il(bw)) ]

with the structure held (fitted in the frequency domain, :mod:`.linear_fit`). The bases
``q`` (:func:`.forward.record_bases`) depend on the Bouc-Wen coefficients only, through
the drive; the pose is bilinear in the gains k_amp_i and the creep weights w_l. So the
outer ``scipy.optimize.least_squares`` runs over ``ln(bw / bw_ref)`` only, and for each
Bouc-Wen set the inner problem — gains and weights, bounded ≥ 0 — is solved on the
bases' Gram matrix (30 × 30: ``‖y − B c‖² = ‖R c − z‖² + const`` with ``BᵀB = RᵀR``).

The input delay D (whole samples) shifts the bases (:func:`.forward.shifted`): the
delay is the D of least cost over ``0 … max_delay`` (:func:`scan_delay`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..parameters import StageParameters
from ..sensors import misalignment_matrix
from .forward import PeaPath, hysteretic_drive, modal_structure, record_bases
from .records import Record

__all__ = ["TimeProblem", "TimeFit", "fit_time", "scan_delay", "uncertainty", "std_names"]


@dataclass(frozen=True)
class TimeFit:
    """Fitted Bouc-Wen (or None), gains, weights; 1σ (relative) of each fitted entry; RMS per noise σ."""

    bw: tuple[float, float, float] | None
    k_amp: np.ndarray
    weights: np.ndarray
    rel_std: dict[str, float]
    noise_ratio: float
    nfev: int
    at_bound: tuple[str, ...] = ()  # Bouc-Wen entries that ended on a bound of the search (×0.1 … ×10)


class TimeProblem:
    """The criterion of the module docstring around ``params`` (the structure held)."""

    def __init__(
        self,
        records: Sequence[Record],
        paths: Sequence[PeaPath],
        params: StageParameters,
        delay: int,
        free_legs: Sequence[int],
        free_lags: Sequence[int],
        fit_bw: bool,
    ) -> None:
        self.records, self.paths, self.params, self.delay = list(records), list(paths), params, int(delay)
        v = params.value_dict()
        self.hysteresis = bool(v["hysteresis"])
        self.bw_ref = np.array([v["bw_alpha"], v["bw_beta"], v["bw_gamma"]], dtype=float)
        self.fit_bw = bool(fit_bw) and self.hysteresis
        self.tau = tuple(v["creep_tau"]) if v["creep"] else ()
        self.k_amp = np.asarray(v["k_amp"], dtype=float).copy()
        self.w = np.asarray(v["creep_weight"], dtype=float).copy() if v["creep"] else np.zeros(0)
        self.free_legs, self.free_lags = list(free_legs), [lag for lag in free_lags if lag < self.w.size]
        self.nb = 1 + self.w.size
        self.modal = modal_structure(params)
        self.mis = misalignment_matrix(params)
        self.y = np.concatenate([(r.pose / r.sigma).ravel() for r in self.records])
        self._key: bytes | None = None
        self._blocks: list[np.ndarray] = []

    # --- the model -----------------------------------------------------------------
    def bw_at(self, x: np.ndarray) -> tuple[float, float, float] | None:
        if not self.hysteresis:
            return None
        bw = self.bw_ref * np.exp(x) if self.fit_bw else self.bw_ref
        return (float(bw[0]), float(bw[1]), float(bw[2]))

    def basis_matrix(self, x: np.ndarray, delay: int | None = None) -> np.ndarray:
        """B (rows: record, sample, axis; columns: leg × basis), weighted by 1/σ; bases cached for the last x."""
        d = self.delay if delay is None else delay
        key = np.asarray(x, dtype=float).tobytes()
        if self._key != key:
            bw = self.bw_at(x)
            self._blocks = []
            for r, path in zip(self.records, self.paths, strict=True):
                q = record_bases(self.modal, hysteretic_drive(path, self.params, bw), path, self.tau, self.mis)
                q /= r.sigma[None, None, :, None]
                self._blocks.append(q)
            self._key = key
        B = np.empty((self.y.size, 6 * self.nb))
        row = 0
        for q in self._blocks:
            n = q.shape[-1]
            view = B[row : row + 6 * n].reshape(n, 6, 6, self.nb)  # [sample, axis, leg, basis]
            view[:d] = 0.0
            view[d:] = q[..., : n - d].transpose(3, 2, 0, 1)
            row += 6 * n
        return B

    def coefficients(self, k_amp: np.ndarray, w: np.ndarray) -> np.ndarray:
        """c[leg · nb + l]: k_amp_leg for l = 0, k_amp_leg · w_l for the lags."""
        return (k_amp[:, None] * np.concatenate([[1.0], w])[None, :]).ravel()

    # --- the inner problem: gains and weights on the Gram matrix ------------------------
    def inner(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The best (k_amp, w) ≥ 0 for the basis matrix B (free legs and lags; the others held)."""
        G, b = B.T @ B, B.T @ self.y
        lam, V = np.linalg.eigh(G)
        keep = lam > 1e-12 * lam.max()
        R = np.sqrt(lam[keep])[:, None] * V[:, keep].T
        z = (V[:, keep].T @ b) / np.sqrt(lam[keep])
        k0, w0 = self.k_amp.copy(), self.w.copy()
        nl, nw = len(self.free_legs), len(self.free_lags)

        def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            k, w = k0.copy(), w0.copy()
            k[self.free_legs], w[self.free_lags] = p[:nl], p[nl:]
            return k, w

        def res(p: np.ndarray) -> np.ndarray:
            return R @ self.coefficients(*unpack(p)) - z

        def jac(p: np.ndarray) -> np.ndarray:
            return R @ self._dc(*unpack(p))

        if nl + nw == 0:
            return k0, w0
        p0 = np.concatenate([k0[self.free_legs], w0[self.free_lags]])
        sol = scipy.optimize.least_squares(res, p0, jac=jac, bounds=(0.0, np.inf), xtol=1e-14, ftol=1e-14)
        return unpack(sol.x)

    def _dc(self, k: np.ndarray, w: np.ndarray) -> np.ndarray:
        """∂c/∂(free gains, free weights)."""
        cols = []
        for leg in self.free_legs:
            e = np.zeros((6, self.nb))
            e[leg] = np.concatenate([[1.0], w])
            cols.append(e.ravel())
        for lag in self.free_lags:
            e = np.zeros((6, self.nb))
            e[:, 1 + lag] = k
            cols.append(e.ravel())
        return np.column_stack(cols)

    def residual(self, x: np.ndarray) -> np.ndarray:
        B = self.basis_matrix(x)
        k, w = self.inner(B)
        return self.y - B @ self.coefficients(k, w)


def scan_delay(problem: TimeProblem, max_delay: int) -> tuple[int, np.ndarray]:
    """The input delay (samples) of least cost over 0 … ``max_delay``, and every cost."""
    x = np.zeros(3)
    costs = []
    for d in range(max_delay + 1):
        B = problem.basis_matrix(x, delay=d)
        k, w = problem.inner(B)
        r = problem.y - B @ problem.coefficients(k, w)
        costs.append(float(r @ r))
    return int(np.argmin(costs)), np.array(costs)


def uncertainty(
    problem: TimeProblem, x: np.ndarray, k: np.ndarray, w: np.ndarray, s2: float | None = None, bw: bool = True
) -> tuple[np.ndarray, float]:
    """1σ of (bw…, free gains, free weights) from the full Jacobian at (x, k, w), and the variance used.

    ``s2`` None: the residual's variance at that point; 1: the noise alone (identifiability).
    ``bw`` False: the Bouc-Wen columns left out (the others' 1σ given the coefficients).
    """
    B = problem.basis_matrix(x)
    c = problem.coefficients(k, w)
    r0 = problem.y - B @ c
    cols = []
    if problem.fit_bw and bw:
        for j in range(3):
            xj = x.copy()
            xj[j] += 1e-5
            cols.append(((problem.y - problem.basis_matrix(xj) @ c) - r0) / 1e-5)
        problem.basis_matrix(x)  # back to the solution's bases
    dc = problem._dc(k, w) if problem.free_legs or problem.free_lags else np.zeros((c.size, 0))
    J = np.column_stack([*cols, -(B @ dc)])
    if s2 is None:
        s2 = float(r0 @ r0) / max(r0.size - J.shape[1], 1)
    if J.shape[1] == 0:
        return np.zeros(0), s2
    try:
        cov = np.linalg.inv(J.T @ J) * s2
        return np.sqrt(np.abs(np.diag(cov))), s2
    except np.linalg.LinAlgError:
        return np.full(J.shape[1], np.inf), s2


def fit_time(problem: TimeProblem, tol: float = 1e-8, with_std: bool = True) -> TimeFit:
    """least_squares over the Bouc-Wen coefficients with the gains and weights projected out.

    ``tol``: the relative change of the cost that ends it; ``with_std`` False skips the 1σ.
    """
    x = np.zeros(3)
    nfev = 1
    if problem.fit_bw:
        sol = scipy.optimize.least_squares(
            problem.residual, x, bounds=(math.log(0.1), math.log(10.0)), diff_step=1e-5, xtol=100 * tol, ftol=tol
        )
        x, nfev = sol.x, int(sol.nfev)
    names = ("bw_alpha", "bw_beta", "bw_gamma")
    edge = tuple(n for n, xi in zip(names, x, strict=True) if problem.fit_bw and abs(abs(xi) - math.log(10.0)) < 1e-6)
    B = problem.basis_matrix(x)
    k, w = problem.inner(B)
    if with_std:
        std, s2 = uncertainty(problem, x, k, w)
        rel = std_names(problem, std, k, w)
    else:
        r = problem.y - B @ problem.coefficients(k, w)
        s2, rel = float(r @ r) / r.size, {}
    return TimeFit(problem.bw_at(x), k, w, rel, math.sqrt(s2), nfev, edge)


def std_names(problem: TimeProblem, std: np.ndarray, k: np.ndarray, w: np.ndarray, bw: bool = True) -> dict[str, float]:
    """The 1σ of :func:`uncertainty` by entry name, relative (a weight: to the larger of fit and prior)."""
    names = [*(("bw_alpha", "bw_beta", "bw_gamma") if problem.fit_bw and bw else ())]
    scale = [1.0] * len(names)
    names += [f"k_amp_{leg + 1}" for leg in problem.free_legs]
    scale += [max(k[leg], 1e-300) for leg in problem.free_legs]
    names += [f"creep_weight_{lag + 1}" for lag in problem.free_lags]
    scale += [max(w[lag], problem.w[lag], 1e-300) for lag in problem.free_lags]
    return {n: float(s / c) for n, s, c in zip(names, std, scale, strict=True)}
