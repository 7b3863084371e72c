"""The DMPC's tracking cost: per-axis weights and the reference feedforward (docs/tracking.md §1-§2).

Cost over the horizon (eq 17 with weights): ``J = (R_s − Y)ᵀ Q̄ (R_s − Y) + r_w ΔU_dᵀ ΔU_d``,
``Q̄ = I_Np ⊗ Q`` with ``Q = Uᵀ diag(w) U`` in leg space: ``U`` is the orthogonal polar
factor of ``(sT)⁻¹`` (the pose axes' directions in leg space, orthonormalised), ``w`` the
six pose-axis weights; equal weights give ``Q = w I`` exactly (the unweighted cost).

Reference feedforward (§1): the reference's own moves over the preview,
``Δu_ff(k+i) = G⁻¹ sT (r(k+i+1) − r(k+i))`` (G the design model's static gain, leg µm
per V; beyond the preview the reference, and so the feedforward, continues along the last
previewed move, :func:`reference_selection_rows`), enter the prediction
over the whole horizon, ``Y = F x + Φ_full ΔU_ff + Φ ΔU_d``; the DMPC optimises the
deviation ``ΔU_d`` (moves held after Nc, as before) and applies ``ΔU = ΔU_ff + ΔU_d``.
Both are linear in the preview window w, so the applied moves gain a window term
``K_ff w``, ``K_ff = D_Nc − (ΦᵀQ̄Φ + r_w I)⁻¹ ΦᵀQ̄ Φ_full D``. On a ramp the feedforward
carries the input along the ramp, so the held tail after Nc no longer pulls the
prediction back and more preview only adds information.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design_model import DesignModel
from .inverse_kinematics import LegSpace
from .settings import DMPCSettings

__all__ = ["TrackingCost", "leg_weight_matrix", "reference_selection_rows", "feedforward_moves_selection"]


def leg_weight_matrix(sT: np.ndarray, weights: tuple[float, ...]) -> np.ndarray:
    """``Q = Uᵀ diag(w) U`` (see the module docstring); ``w I`` when the weights are equal."""
    w = np.asarray(weights, dtype=float)
    if np.all(w == w[0]):
        return w[0] * np.eye(6)
    W, _, Vt = np.linalg.svd(np.linalg.inv(sT))
    U = W @ Vt
    Q = U.T @ np.diag(w) @ U
    return (Q + Q.T) / 2


def reference_selection_rows(Np: int, L: int, extrapolate: bool) -> np.ndarray:
    """(Np+1, L+1): row i (i = 0 … Np) gives r(k+i) from the window r(k) … r(k+L).

    Inside the preview (i ≤ L) it picks slot i. Beyond it the last previewed reference is
    held (slot L), or with ``extrapolate`` (and L ≥ 1) continued along the last previewed
    move: ``r(k+L) + (i − L)(r(k+L) − r(k+L−1))``.
    """
    S = np.zeros((Np + 1, L + 1))
    for i in range(Np + 1):
        if i <= L:
            S[i, i] = 1.0
        elif extrapolate and L >= 1:
            S[i, L], S[i, L - 1] = 1.0 + (i - L), -float(i - L)
        else:
            S[i, L] = 1.0
    return S


def feedforward_moves_selection(Np: int, L: int, extrapolate: bool) -> np.ndarray:
    """(Np, L+1): the reference's move r(k+i+1) − r(k+i), i = 0 … Np−1, from the window."""
    S = reference_selection_rows(Np, L, extrapolate)
    return S[1:] - S[:-1]


@dataclass(frozen=True)
class TrackingCost:
    """The weighted prediction products and the feedforward's pieces of one design."""

    Q: np.ndarray  # (6, 6) leg-space weight
    QPhi: np.ndarray  # (6 Np, 6 Nc)  Q̄ Φ
    PhiTQPhi: np.ndarray  # (6 Nc, 6 Nc)  Φᵀ Q̄ Φ
    PhiTQPhi_full: np.ndarray  # (6 Nc, 6 Np)  Φᵀ Q̄ Φ_full
    Gi_sT: np.ndarray  # (6, 6)  G⁻¹ sT: leg volts per pose (SI)
    feedforward: bool
    Np: int
    Nc: int

    @classmethod
    def of(
        cls, legs: LegSpace, st: DMPCSettings, dm: DesignModel, Phi: np.ndarray, Phi_full: np.ndarray
    ) -> TrackingCost:
        Q = leg_weight_matrix(legs.matrix, st.tracking_weights)
        if np.array_equal(Q, Q[0, 0] * np.eye(6)):
            QPhi = Q[0, 0] * Phi
        else:
            QPhi = np.kron(np.eye(st.Np), Q) @ Phi
        G = dm.C @ np.linalg.solve(np.eye(dm.n) - dm.A, dm.B)  # static gain, leg µm per V
        return cls(
            Q=Q,
            QPhi=QPhi,
            PhiTQPhi=Phi.T @ QPhi,
            PhiTQPhi_full=QPhi.T @ Phi_full,
            Gi_sT=np.linalg.solve(G, legs.matrix),
            feedforward=st.reference_feedforward,
            Np=st.Np,
            Nc=st.Nc,
        )

    def selection(self, L: int) -> np.ndarray:
        """The reference rows r(k) … r(k+Np) from the window (extrapolated with the feedforward on)."""
        return reference_selection_rows(self.Np, L, self.feedforward)

    def feedforward_gain(self, H: np.ndarray, L: int) -> np.ndarray:
        """``K_ff`` (6 Nc, 6(L+1)): the applied moves' window term; zero when switched off."""
        n_du = 6 * self.Nc
        if not self.feedforward or L == 0:
            return np.zeros((n_du, 6 * (L + 1)))
        D = np.kron(feedforward_moves_selection(self.Np, L, True), self.Gi_sT)
        return D[:n_du] - np.linalg.solve(H, self.PhiTQPhi_full @ D)
