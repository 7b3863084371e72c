"""Linear dynamics of the stage (paper eqs 9-14, corrected; docs/model.md §2).

``M q'' + C q' + K q = Tᵀ f``, ``f_i = k_s,i k_amp,i d_e u_i`` with ``u_i`` the
voltage-equivalent drive of leg i about its bias (κ and hysteresis enter through u,
see :mod:`plant_model.plant`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .kinematics import leg_matrix, radial_matrix
from .parameters import StageParameters

__all__ = ["StageDynamics", "DiscreteModel", "modes", "zoh"]


@dataclass(frozen=True)
class DiscreteModel:
    """Exact zero-order-hold model ``x⁺ = Ad x + Bd u`` for step ``step_s`` (docs/model.md §2)."""

    step_s: float
    Ad: np.ndarray
    Bd: np.ndarray


def zoh(A: np.ndarray, B: np.ndarray, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order hold of ``x' = A x + B u`` over ``step_s``: the block matrix exponential (docs/model.md §2)."""
    import scipy.linalg  # here, not at import: the references and the run need no scipy

    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A * step_s
    blk[:n, n:] = B * step_s
    E = scipy.linalg.expm(blk)
    return E[:n, :n].copy(), E[:n, n:].copy()


def modes(K: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undamped natural frequencies (Hz, ascending) and M-normalised mode shapes of (K, M)."""
    import scipy.linalg

    w2, phi = scipy.linalg.eigh(K, M)
    return np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi), phi


class StageDynamics:
    """M, K, C and the continuous and discrete state spaces of one parameter set.

    State ``x_m = [q; q']`` (12), input: the six leg drives in V about bias.
    """

    def __init__(self, params: StageParameters, with_peas: bool = True) -> None:
        self.params = params
        self.with_peas = with_peas
        self.T = leg_matrix(params)
        self._zoh_cache: dict[float, DiscreteModel] = {}

    @cached_property
    def M(self) -> np.ndarray:
        """Mass matrix diag(m_p, m_p, I_zp, I_x, I_y, m_z) (eq 9)."""
        i = self.params.inertia
        return np.diag([i.m_p, i.m_p, i.I_zp, i.I_x, i.I_y, i.m_z])

    def stiffness(self, with_peas: bool | None = None) -> np.ndarray:
        """K = Tᵀ K_L T + k_t T_tᵀ T_t with k_a = k_ja + k_s,in, k_z = k_jz + k_s,out (docs/model.md §2)."""
        s = self.params.stiffness
        peas = self.with_peas if with_peas is None else with_peas
        k_a = s.k_ja + (s.k_s_in if peas else 0.0)
        k_z = s.k_jz + (s.k_s_out if peas else 0.0)
        K_L = np.diag([k_a, k_a, k_a, k_z, k_z, k_z])
        Tt = radial_matrix(self.params)
        return self.T.T @ K_L @ self.T + s.k_t * Tt.T @ Tt

    @cached_property
    def K(self) -> np.ndarray:
        return self.stiffness()

    @cached_property
    def _modes(self) -> tuple[np.ndarray, np.ndarray]:
        return modes(self.K, self.M)

    @property
    def mode_frequencies_hz(self) -> np.ndarray:
        """Natural frequencies of (K, M), Hz, ascending."""
        return self._modes[0]

    @property
    def mode_shapes(self) -> np.ndarray:
        """M-normalised mode shapes Φ (columns), Φᵀ M Φ = I."""
        return self._modes[1]

    @cached_property
    def C(self) -> np.ndarray:
        """Modal damping C = M Φ diag(2 ζ ω_i) Φᵀ M (docs/model.md §2)."""
        f, phi = self._modes
        w = 2 * np.pi * f
        return self.M @ phi @ np.diag(2 * self.params.stiffness.zeta * w) @ phi.T @ self.M

    @cached_property
    def input_gain(self) -> np.ndarray:
        """diag(k_s,i k_amp,i d_e): force per volt on each leg (eq 11)."""
        p = self.params
        return np.diag(np.array(p.stiffness.k_s) * np.array(p.actuator.k_amp) * p.actuator.d_e)

    @cached_property
    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """``A_c = [[0, I], [−M⁻¹K, −M⁻¹C]]``, ``B_c = [0; M⁻¹ Tᵀ diag(k_s k_amp d_e)]``."""
        Minv = np.linalg.inv(self.M)
        Z, I6 = np.zeros((6, 6)), np.eye(6)
        A = np.block([[Z, I6], [-Minv @ self.K, -Minv @ self.C]])
        B = np.vstack([Z, Minv @ self.T.T @ self.input_gain])
        return A, B

    @cached_property
    def static_gain(self) -> np.ndarray:
        """Pose per volt at DC: K⁻¹ Tᵀ diag(k_s k_amp d_e) (the matrix G of docs/model.md §3)."""
        return np.linalg.solve(self.K, self.T.T @ self.input_gain)

    def discrete(self, step_s: float) -> DiscreteModel:
        """Exact ZOH discretisation for ``step_s`` via the block matrix exponential, cached."""
        if not step_s > 0:
            raise ValueError(f"step_s must be > 0, got {step_s!r}")
        model = self._zoh_cache.get(step_s)
        if model is None:
            model = DiscreteModel(step_s, *zoh(*self.continuous, step_s))
            self._zoh_cache[step_s] = model
        return model

    def strokes(self) -> np.ndarray:
        """Single-DOF strokes (docs/model.md §3): 2·50 V / max_i |(G⁻¹)_ij| per pose coordinate."""
        a = self.params.actuator
        span = a.V_max - a.V_min
        Ginv = np.linalg.inv(self.static_gain)
        return span / np.max(np.abs(Ginv), axis=0)
