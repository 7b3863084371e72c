"""Discrete MPC of the stage (paper eqs 13-20, corrected; docs/model.md §5).

Fig. 6 loop: task reference → T (scaled) → leg reference → DMPC → volts; measured pose
→ T (scaled) → leg output → observer → DMPC.

Formulation
-----------
- Design model (:mod:`controller.design_model`) ``(A_m, B_m, C_m)``, leg space, µm, V.
- Augmented model (eq 15): ``x = [Δx_m; y]``, ``A = [[A_m, 0], [C_m A_m, I]]``,
  ``B = [B_m; C_m B_m]``, ``C = [0, I]``.
- ``F = [CA; …; CA^Np]``, ``Φ`` block lower-Toeplitz with blocks ``C A^(i−j) B``.
- Reference stack ``R_s``: row block i (i = 1 … Np, predicted y(k+i)) holds the leg
  reference r(k+i) from the preview window r(t_k) … r(t_k+L) while the preview lasts;
  beyond it the last previewed reference is held, or, with the reference feedforward on
  (docs/tracking.md §1), continued along the last previewed move. L = 0 gives the
  paper's ``1_Np ⊗ r(k)``.
- Unconstrained optimum (eq 20): ``ΔU = (ΦᵀΦ + r_w I)⁻¹ Φᵀ (R_s − F x(k))``; receding
  horizon ``u(k) = u(k−1) + Δu(k)``.
- Constraints (eq 18): when the unconstrained ΔU keeps every cumulative u and every Δu of
  the horizon inside its bounds it is the constrained optimum (solver_status 0);
  otherwise OSQP (:mod:`controller.qp`) solves it (1), or its iteration budget
  ``max_iter`` runs out (2: OSQP's "inaccurate" and "max iterations" arise only there)
  and its last iterate's first move is applied; 3: the solver failed, u(k−1) is held.
  The applied move is clipped to its bounds after every solve, so a budget-exhausted
  step applies clip(u(k−1) + clip(Δu₁, ±Δu_max), u_min, u_max), the iterate kept as the
  next warm start (docs/worst-case.md §2).

State estimate and disturbance
------------------------------
The observer (:mod:`controller.observer`) is a steady-state Kalman filter in filtered
form on the design model plus six integrating input disturbances. At sample k it takes
y(k) = s T q_meas(k) and u(k−1) and returns ξ̂(k|k) = [x̂_m(k|k); d̂(k)]. The DMPC's state
is ``x(k) = [x̂_m(k|k) − x̂_m(k−1|k−1); C_m x̂_m(k|k)]``: the disturbance estimate enters
through x̂_m (the filter models it, so x̂_m is unbiased under a constant offset) and the
Δx formulation of eq (15) then cancels a constant offset (offset-free).

Speed
-----
Everything up to the unconstrained ΔU is affine in the stacked vector
``z = [ξ̂(k−1|k−1); u(k−1); preview window; q_meas(k); 1]``, so one precomputed matrix
gives, in one product, ξ̂(k|k), the candidate u(k), ΔU and the horizon's normalised
constraint values c and −c (max ≤ 1 ⇔ feasible). Non-finite inputs propagate into that
product; they are detected there (off the fast path), the preview push is undone and a
ValueError names the input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..plant_model.parameters import StageParameters
from .design_model import DesignModel, design_model
from .inverse_kinematics import LegSpace
from .learning import PeriodicLearning
from .observer import SteadyStateKalman
from .preview import PreviewBuffer
from .qp import QP_FAILED, MoveQP
from .settings import DMPCSettings
from .tracking import TrackingCost

__all__ = ["DMPC", "DMPCStatus", "prediction_matrices", "augmented_model"]

STATUS_FAST, STATUS_SOLVED, STATUS_INACCURATE, STATUS_FAILED = 0, 1, 2, 3


class DMPCStatus(NamedTuple):
    """docs/interfaces.md §5 outputs: solver_status (0 fast path, 1 solved, 2 inaccurate/max-iter,
    3 failed: u(k−1) held), qp_iterations, bound_active (the unconstrained optimum
    violated a bound somewhere in the horizon)."""

    solver_status: int
    qp_iterations: int
    bound_active: bool


def augmented_model(dm: DesignModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq (15): ``A = [[A_m, 0], [C_m A_m, I]]``, ``B = [B_m; C_m B_m]``, ``C = [0, I]``."""
    n = dm.n
    A = np.zeros((n + 6, n + 6))
    A[:n, :n] = dm.A
    A[n:, :n] = dm.C @ dm.A
    A[n:, n:] = np.eye(6)
    B = np.vstack([dm.B, dm.C @ dm.B])
    C = np.zeros((6, n + 6))
    C[:, n:] = np.eye(6)
    return A, B, C


def prediction_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, Np: int, Nc: int) -> tuple[np.ndarray, np.ndarray]:
    """``F = [CA; CA²; …; CA^Np]`` and block lower-Toeplitz ``Φ`` (blocks ``C A^(i−j) B``)."""
    ny, m = C.shape[0], B.shape[1]
    F = np.zeros((ny * Np, A.shape[0]))
    Phi = np.zeros((ny * Np, m * Nc))
    CAk = C.copy()  # C A^(i-1)
    markov = []
    for i in range(Np):
        markov.append(CAk @ B)  # C A^i B
        CAk = CAk @ A
        F[ny * i : ny * (i + 1)] = CAk
    for i in range(Np):
        for j in range(min(i + 1, Nc)):
            Phi[ny * i : ny * (i + 1), m * j : m * (j + 1)] = markov[i - j]
    return F, Phi


@dataclass(frozen=True)
class _Layout:
    """Index map of the stacked vector z = [ξ̂; u(k−1); w (L+1 references); q_meas; 1]."""

    n_xi: int
    i_u: int
    i_w: int
    i_q: int
    i_1: int
    nz: int

    @classmethod
    def of(cls, n_xi: int, L: int) -> _Layout:
        i_u = n_xi
        i_w = i_u + 6
        i_q = i_w + 6 * (L + 1)
        i_1 = i_q + 6
        return cls(n_xi, i_u, i_w, i_q, i_1, i_1 + 1)


class DMPC:
    """The DMPC of docs/model.md §5 with observer, preview and OSQP constraints.

    Parameters
    ----------
    params : StageParameters
        The nominal plant (design model) and the controller defaults.
    settings : DMPCSettings, optional
        Defaults to ``DMPCSettings.from_parameters(params)``.

    Notes
    -----
    ``step(reference_pose, measured_pose)`` at sample k takes the (led) reference
    r(t_k + L Ts) and the measured pose q_meas(t_k), both task space, SI, and returns the
    six voltages to apply over [t_k, t_k+1) (docs/interfaces.md §1-§2).
    """

    def __init__(self, params: StageParameters, settings: DMPCSettings | None = None) -> None:
        st = settings if settings is not None else DMPCSettings.from_parameters(params)
        if not isinstance(st, DMPCSettings):
            raise TypeError(f"settings must be a DMPCSettings, got {type(st).__name__}")
        self.params = params
        self.settings = st
        Np, Nc, L = st.Np, st.Nc, st.preview_samples
        self.design = dm = design_model(
            params, st.sample_time, st.output_scale, st.amplifier_in_model, st.amp_cutoff_hz, st.loop_delay_samples
        )
        self.observer = kf = SteadyStateKalman(dm, st.kf_process_std, st.kf_measurement_std, st.kf_state_std)
        self.legs = LegSpace(params, st.output_scale)
        A, B, C = augmented_model(dm)
        self.F, Phi_full = prediction_matrices(A, B, C, Np, Np)
        self.Phi = Phi = np.ascontiguousarray(Phi_full[:, : 6 * Nc])
        self.tracking = trk = TrackingCost.of(self.legs, st, dm, Phi, Phi_full)
        self.H = H = trk.PhiTQPhi + st.r_w * np.eye(6 * Nc)
        self.K_mpc = np.linalg.solve(H, trk.QPhi.T)  # eq (20), weighted (docs/tracking.md §2)
        self.reference_selection = np.kron(trk.selection(L)[1:], np.eye(6))
        self.feedforward_gain = trk.feedforward_gain(H, L)
        self.learning = PeriodicLearning(st.learning_period, st.learning_gain, st.learning_q_halfwidth)
        z = _Layout.of(kf.n, L)
        self._G = self._stacked_gain(z)
        self._allocate(z)
        self.qp = MoveQP(H, Nc, self._du_max, st.osqp_options())
        self.initial_output = np.full(6, st.V_bias)
        self.reset()

    def _stacked_gain(self, z: _Layout) -> np.ndarray:
        """G: one product G z gives [ξ̂(k|k); u(k−1); ΔU; the scaled constraint rows] (eq 20)."""
        st, kf, dm = self.settings, self.observer, self.design
        Np, Nc, L = st.Np, st.Nc, st.preview_samples
        n_xi, n_m, nz, i_u, i_w, i_q, i_1 = z.n_xi, dm.n, z.nz, z.i_u, z.i_w, z.i_q, z.i_1
        Vb = st.V_bias
        sT = self.legs.matrix
        # ξ̂(k|k) = M_xi ξ̂ + M_u (u − Vb) + L sT q
        G_xi = np.zeros((n_xi, nz))
        G_xi[:, :n_xi] = kf.M_xi
        G_xi[:, i_u : i_u + 6] = kf.M_u
        G_xi[:, i_1] = -kf.M_u @ np.full(6, Vb)
        G_xi[:, i_q : i_q + 6] = kf.L @ sT
        # x(k) = [S ξ̂(k|k) − S ξ̂(k−1|k−1); C_m S ξ̂(k|k)]
        S = np.zeros((n_m, n_xi))
        S[:, :n_m] = np.eye(n_m)
        G_x = np.vstack([S @ G_xi, dm.C @ S @ G_xi])
        G_x[:n_m, :n_xi] -= S
        # ΔU = K (R_s − F x)
        G_R = np.zeros((6 * Np, nz))
        G_R[:, i_w : i_w + 6 * (L + 1)] = self.reference_selection @ np.kron(np.eye(L + 1), sT)
        G_du = self.K_mpc @ (G_R - self.F @ G_x)
        G_du[:, i_w : i_w + 6 * (L + 1)] += self.feedforward_gain  # docs/tracking.md §1
        # U_cum = 1⊗u(k−1) + L_Σ ΔU (absolute volts)
        L_sum = np.kron(np.tril(np.ones((Nc, Nc))), np.eye(6))
        ones_u = np.zeros((6 * Nc, nz))
        ones_u[:, i_u : i_u + 6] = np.tile(np.eye(6), (Nc, 1))
        G_ucum = ones_u + L_sum @ G_du
        u_min, u_max, du_max = np.array(st.u_min), np.array(st.u_max), np.array(st.du_max)
        mid, half = np.tile((u_min + u_max) / 2, Nc), np.tile((u_max - u_min) / 2, Nc)
        G_cu = (G_ucum - np.outer(mid, np.eye(nz)[i_1])) / half[:, None]
        G_cdu = G_du / np.tile(du_max, Nc)[:, None]
        self._u_min, self._u_max, self._du_max, self._du_min = u_min, u_max, du_max, -du_max
        return np.ascontiguousarray(np.vstack([G_xi, G_ucum[:6], G_du, G_cu, G_cdu, -G_cu, -G_cdu]))

    def _allocate(self, z: _Layout) -> None:
        """The stacked vector z, its views, the two output buffers of G z and the QP's vectors."""
        n_xi, i_u, i_w, i_q, L = z.n_xi, z.i_u, z.i_w, z.i_q, self.settings.preview_samples
        n_du = 6 * self.settings.Nc
        o_u, o_du, o_c = n_xi, n_xi + 6, n_xi + 6 + n_du
        n_out = o_c + 4 * n_du
        self._z = np.zeros(z.nz)
        v = self._z
        self._z_xi, self._z_u = v[:n_xi], v[i_u : i_u + 6]
        self._z_head = v[: n_xi + 6]
        self._z_q = v[i_q : i_q + 6]
        self._i_1 = z.i_1
        self._n_xi = n_xi
        self.preview = PreviewBuffer(L, v[i_w : i_w + 6 * (L + 1)])
        self._outs = [np.zeros(n_out), np.zeros(n_out)]
        self._views = [(o[: n_xi + 6], o[o_u : o_u + 6], o[o_du : o_du + n_du], o[o_c:], o[:n_xi]) for o in self._outs]
        self._flip = 0
        self._n_du = n_du
        self._force_qp = self.settings.force_qp
        self._xw = np.zeros(n_du)
        self._zero_du, self._zero_y = np.zeros(n_du), np.zeros(2 * n_du)
        self._held_du, self._held_y = np.zeros(n_du), np.zeros(2 * n_du)

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Back to home: ξ̂ = 0, u(k−1) = V_bias, empty preview, no warm start."""
        self._z[:] = 0.0
        self._z[self._i_1] = 1.0
        self._z_u[:] = self.settings.V_bias
        self.preview.count = 0
        self._prev_du = self._zero_du
        self._prev_y = self._zero_y
        self.solver_status, self.qp_iterations, self.bound_active = 0, 0, False
        self.qp.set_rho(None)
        self.learning.reset()

    @property
    def status(self) -> DMPCStatus:
        """(solver_status, qp_iterations, bound_active) of the last step."""
        return DMPCStatus(self.solver_status, self.qp_iterations, self.bound_active)

    @property
    def last_du(self) -> np.ndarray:
        """ΔU (6 Nc) of the last step: the unconstrained optimum or OSQP's solution."""
        return self._prev_du.copy()

    @property
    def state_estimate(self) -> np.ndarray:
        """ξ̂(k|k) = [x̂_m; d̂] after the last step."""
        return self._z_xi.copy()

    @property
    def u_prev(self) -> np.ndarray:
        """The last applied command, V."""
        return self._z_u.copy()

    # ------------------------------------------------------------------ step
    def step(self, reference_pose: Any, measured_pose: Any) -> np.ndarray:
        """One sample: (led) task-space reference and measured pose (SI) → six volts.

        With learning on (docs/tracking.md §3) the reference pushed into the preview is
        r(t_k + L Ts) plus the correction learned for that phase, and after the step the
        error r(t_k) − q_meas(t_k) of this sample updates the learning memory.
        """
        self._z_q[:] = measured_pose
        learn = self.learning
        if learn.on:
            self.preview.push(learn.corrected(reference_pose, self.preview.L))
            u = self._step(reference_pose, measured_pose)
            learn.update(self.preview.oldest, self._z_q)
            return u
        self.preview.push(reference_pose)
        return self._step(reference_pose, measured_pose)

    def _step(self, reference_pose: Any, measured_pose: Any) -> np.ndarray:
        """The step after the push; the caller's inputs only name a bad value."""
        f = self._flip
        self._flip = 1 - f
        out = self._outs[f]
        head, u_new, du, c, xi = self._views[f]
        self._G.dot(self._z, out)
        feasible = c[c.argmax()] <= 1.0  # NaN fails this test
        if feasible and not self._force_qp:
            self._z_head[:] = head
            self._prev_du = du
            self._prev_y = self._zero_y
            self.solver_status, self.qp_iterations, self.bound_active = 0, 0, False
            return u_new.copy()
        if not np.isfinite(out).all():
            self._flip = f  # the buffer holding the previous ΔU stays untouched
            self.preview.undo_push()
            self._bad_input(reference_pose, measured_pose)
        return self._constrained(xi, du, not feasible)

    def _constrained(self, xi: np.ndarray, du_unc: np.ndarray, bound_active: bool) -> np.ndarray:
        n = self._n_du
        u_prev = self._z_u
        qp = self.qp
        np.subtract(self._u_min, u_prev, out=qp.l_cum[0])
        qp.l_cum[1:] = qp.l_cum[0]
        np.subtract(self._u_max, u_prev, out=qp.u_cum[0])
        qp.u_cum[1:] = qp.u_cum[0]
        # warm start: the previous ΔU shifted by one move (last move 0); dual as it was
        xw = self._xw
        xw[: n - 6] = self._prev_du[6:]
        xw[n - 6 :] = 0.0
        code = qp.solve(du_unc, xw, self._prev_y)
        self._z_xi[:] = xi
        if code == QP_FAILED:
            self._prev_du, self._prev_y = self._zero_du, self._zero_y
            u = u_prev.copy()
        else:
            du1 = np.minimum(np.maximum(qp.x[:6], self._du_min), self._du_max)
            u = np.minimum(np.maximum(u_prev + du1, self._u_min), self._u_max)
            self._held_du[:] = qp.x
            self._held_y[:] = qp.y
            self._prev_du, self._prev_y = self._held_du, self._held_y
            u_prev[:] = u
        self.solver_status, self.qp_iterations, self.bound_active = code, qp.iterations, bound_active
        return u

    def _bad_input(self, reference_pose: Any, measured_pose: Any) -> None:
        for name, v in (("reference_pose", reference_pose), ("measured_pose", measured_pose)):
            a = np.asarray(v, dtype=float)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"DMPC.step: {name} must be finite, got {a.tolist()!r}")
        raise ValueError(
            "DMPC.step: inputs out of range (the prediction overflowed): reference_pose="
            f"{np.asarray(reference_pose, float).tolist()!r}, "
            f"measured_pose={np.asarray(measured_pose, float).tolist()!r}"
        )

    # ------------------------------------------------------------------ state
    def snapshot(self) -> dict[str, Any]:
        """Everything the continuation depends on (plain numpy arrays and ints, picklable).

        Keys: ``xi`` ξ̂(k|k), ``u_prev`` (V), ``preview_count``/``preview_window``, ``du``/``y``
        (OSQP warm start: last ΔU and dual), ``solver_status``, ``qp_iterations``,
        ``bound_active``, ``rho``, and the learning memory ``learning_phase``,
        ``learning_c``, ``learning_v`` (docs/tracking.md §3).
        """
        return {
            "xi": self._z_xi.copy(),
            "u_prev": self._z_u.copy(),
            "preview_count": self.preview.snapshot()[0],
            "preview_window": self.preview.snapshot()[1],
            "du": self._prev_du.copy(),
            "y": self._prev_y.copy(),
            "solver_status": int(self.solver_status),
            "qp_iterations": int(self.qp_iterations),
            "bound_active": bool(self.bound_active),
            "rho": self.qp.rho,
            **self.learning.snapshot(),
        }

    def check_snapshot(self, state: dict[str, Any]) -> None:
        """Refuse a snapshot this DMPC cannot continue from (docs/interfaces.md §5), as the native one does."""
        xi = np.asarray(state["xi"], float)
        if xi.shape != self._z_xi.shape:
            raise ValueError(f"snapshot state size {xi.shape} does not match this DMPC's {self._z_xi.shape}")
        count, last = int(state["preview_count"]), self.preview.L + 1
        if not 0 <= count <= last:
            raise ValueError(f"DMPC state: preview_count must lie in 0 … {last}, got {count}")
        arrays = ("xi", "u_prev", "preview_window", "du", "y")
        if not all(np.isfinite(np.asarray(state[k], float)).all() for k in arrays):
            raise ValueError("DMPC state: xi, u_prev, preview, du and y must be finite")
        rho = float(state["rho"])
        if not (math.isfinite(rho) and rho > 0):
            raise ValueError(f"DMPC state: rho must be a finite number > 0, got {rho!r}")
        self.learning.check(state)
        status = (int(state["solver_status"]), int(state["qp_iterations"]))
        if not (0 <= status[0] <= 3 and status[1] >= 0):
            raise ValueError(
                f"DMPC state: status ({status[0]}, {status[1]}, {int(state['bound_active'])}) is not a DMPC status"
            )

    def restore(self, state: dict[str, Any]) -> None:
        """Back to a :meth:`snapshot` (also into a fresh instance with the same settings)."""
        self.check_snapshot(state)
        xi = np.asarray(state["xi"], float)
        self._z_xi[:] = xi
        self._z_u[:] = state["u_prev"]
        self.preview.restore((state["preview_count"], state["preview_window"]))
        self._held_du[:] = state["du"]
        self._held_y[:] = state["y"]
        self._prev_du, self._prev_y = self._held_du, self._held_y
        self.solver_status = int(state["solver_status"])
        self.qp_iterations = int(state["qp_iterations"])
        self.bound_active = bool(state["bound_active"])
        self.qp.set_rho(state["rho"])
        if "learning_c" in state:
            self.learning.restore(state)
