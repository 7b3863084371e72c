"""Steady-state Kalman filter with integrating input disturbances (docs/model.md §5, "State").

Observer model on ξ = [x_m; d] (design model states plus six input disturbances, V):

.. math::

    x_m(k+1) = A_m x_m(k) + B_m u(k) + E_m d(k),\\quad d(k+1) = d(k) + w_d(k),
    \\quad y(k) = C_m x_m(k) + v(k)

Current-estimator (filtered) form, so the DMPC at sample k uses y(k) (docs/interfaces.md §1):

- at sample k the filter receives the measured leg output ``y(k) = s T q_meas(k)`` and
  the command ``u(k-1)`` applied over [k-1, k);
- predict ``ξ⁻ = A_o ξ̂(k-1|k-1) + B_o u(k-1)``, correct
  ``ξ̂(k|k) = ξ⁻ + L (y(k) - C_o ξ⁻)``, ``L = P C_oᵀ (C_o P C_oᵀ + R)⁻¹`` with P the
  stabilising solution of the filter DARE (``scipy.linalg.solve_discrete_are``).

So ``ξ̂(k|k) = M_ξ ξ̂(k-1|k-1) + M_u u(k-1) + L y(k)``; :class:`SteadyStateKalman` exposes
these three matrices, which the DMPC fuses into its gain. Modelling the constant input
disturbance makes the estimate unbiased under a constant offset, which with the Δx
(velocity) formulation of eq (15) gives offset-free tracking.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .design_model import DesignModel

__all__ = ["SteadyStateKalman"]


class SteadyStateKalman:
    """Steady-state filtered-form Kalman filter on the design model plus input disturbances.

    Parameters
    ----------
    model : DesignModel
        Leg-space design model (scaled).
    disturbance_std : float
        Std of the disturbances' random walk per sample, V.
    measurement_std : float
        Std of each leg-space measurement, scaled units (µm).
    state_std : float
        Small white process noise on every model state (regularisation), scaled units.
    """

    def __init__(self, model: DesignModel, disturbance_std: float, measurement_std: float, state_std: float) -> None:
        n = model.n
        no = n + 6
        A = np.zeros((no, no))
        A[:n, :n] = model.A
        A[:n, n:] = model.E
        A[n:, n:] = np.eye(6)
        B = np.zeros((no, 6))
        B[:n] = model.B
        C = np.zeros((6, no))
        C[:, :n] = model.C
        Q = np.zeros((no, no))
        Q[:n, :n] = state_std**2 * np.eye(n)
        Q[n:, n:] = disturbance_std**2 * np.eye(6)
        R = measurement_std**2 * np.eye(6)
        P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
        L = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        IKC = np.eye(no) - L @ C
        self.model = model
        self.A, self.B, self.C = A, B, C
        self.P = P
        self.L = L
        self.M_xi = IKC @ A
        self.M_u = IKC @ B
        self.n = no
        self.n_model = n
        self.xi = np.zeros(no)

    def reset(self) -> None:
        """Back to the home estimate (all deviations zero)."""
        self.xi[:] = 0.0

    def update(self, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """One filter step: ``y(k)`` (scaled leg output), ``u(k-1)`` (V about bias) → ξ̂(k|k).

        The reference implementation; the DMPC uses the same matrices fused into its gain.
        """
        self.xi = self.M_xi @ self.xi + self.M_u @ np.asarray(u_prev, float) + self.L @ np.asarray(y, float)
        return self.xi

    @property
    def disturbance(self) -> np.ndarray:
        """Current input-disturbance estimate d̂ (V)."""
        return self.xi[self.n_model :]

    def spectral_radius(self) -> float:
        """Largest |eigenvalue| of the estimation error dynamics (I − L C) A (< 1: stable)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.M_xi))))
