"""The constrained move of the DMPC as an OSQP problem in x = ΔU (docs/model.md §5, eq 18).

.. math::

    \\min_x \\tfrac12 x^T P x + q^T x \\quad\\text{s.t.}\\quad l \\le A x \\le u,

    P = 2(Φ^TΦ + r_w I),\\ q = -2Φ^T(R_s - F x(k)) = -P\\,ΔU_{unc},
    \\ A = [L_Σ; I],\\ L_Σ = \\mathrm{tril}(1_{N_c×N_c}) ⊗ I_6,

    l = [1⊗(u_{min} - u(k-1)); 1⊗(-Δu_{max})],\\ u = [1⊗(u_{max} - u(k-1)); 1⊗Δu_{max}].

P and A are set up once; q, l, u are updated per step. Every solve is warm-started
explicitly from the caller's data (the DMPC passes the shifted previous ΔU and the
previous dual, unshifted: in a saturated steady state that is the exact solution), and the adaptive rho the
solver ended with is tracked (:attr:`MoveQP.rho`, part of the DMPC snapshot) and re-applied
after a restore, so the result depends only on the data and that state: a restored
controller continues bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import osqp
import scipy.sparse as sp

__all__ = ["MoveQP", "QP_SOLVED", "QP_INACCURATE", "QP_FAILED"]

QP_SOLVED = 1
QP_INACCURATE = 2  # the iteration budget (max_iter) ran out: the last iterate (docs/worst-case.md §2)
QP_FAILED = 3

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_INACCURATE = (int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE), int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED))


class MoveQP:
    """OSQP wrapper for the DMPC's move problem (see module docstring).

    Parameters
    ----------
    H : (n, n) array
        ``Φ^TΦ + r_w I`` (n = 6 Nc).
    Nc : int
        Control horizon.
    du_max : (6,) array
        Move bound per leg, V.
    options : dict
        OSQP settings.
    """

    def __init__(self, H: np.ndarray, Nc: int, du_max: np.ndarray, options: dict) -> None:
        n = 6 * Nc
        self.n = n
        self.P = 2.0 * H
        self.negP = -self.P
        L_sum = np.kron(np.tril(np.ones((Nc, Nc))), np.eye(6))
        self.A = np.vstack([L_sum, np.eye(n)])
        self.l = np.concatenate([np.full(n, -1.0), np.tile(-du_max, Nc)])
        self.u = np.concatenate([np.full(n, 1.0), np.tile(du_max, Nc)])
        self.q = np.zeros(n)
        self.l_cum = self.l[:n].reshape(Nc, 6)  # 1⊗(u_min − u(k−1)), written by the caller
        self.u_cum = self.u[:n].reshape(Nc, 6)
        self.rho_nominal = float(options.get("rho", 0.1))
        self.rho = self.rho_nominal  # the solver's current rho (adaptive rho persists across solves)
        self.prob = osqp.OSQP()
        self.prob.setup(
            sp.triu(sp.csc_matrix(self.P), format="csc"),
            self.q,
            sp.csc_matrix(self.A),
            self.l,
            self.u,
            **options,
        )
        self._solver = self.prob._solver
        self._solver_rho = self.rho
        self.x = np.zeros(n)
        self.y = np.zeros(2 * n)
        self.iterations = 0
        self.osqp_status = 0

    def set_rho(self, rho: float | None = None) -> None:
        """The rho the next solve starts from (``None``: the nominal one); reset/restore use it.

        Applied lazily, and only when it differs from the solver's, through the same
        ``update_rho`` the adaptive rule uses, so a restored solver refactors exactly as
        the original did.
        """
        self.rho = self.rho_nominal if rho is None else float(rho)

    def solve(self, du_unc: np.ndarray, x0: np.ndarray, y0: np.ndarray) -> int:
        """Solve for ΔU given the unconstrained optimum (→ q = −P ΔU_unc); the cumulative
        bounds are what the caller wrote into :attr:`l_cum`/:attr:`u_cum` ((Nc, 6) views).

        ``x0``/``y0``: warm start. Returns QP_SOLVED, QP_INACCURATE or QP_FAILED; the
        primal/dual land in :attr:`x` / :attr:`y`, the iteration count in :attr:`iterations`.
        The pinned osqp 1.1.3's solver object is called directly (its Python wrapper adds
        ~15 µs per solve); every bound is finite, so the wrapper's OSQP_INFTY clamp is moot.
        """
        np.dot(self.negP, du_unc, out=self.q)
        s = self._solver
        s.update_data_vec(q=self.q, l=self.l, u=self.u)
        if self._solver_rho != self.rho:
            s.update_rho(self.rho)
            self._solver = self.prob._solver
        self._solver_rho = self.rho
        s.warm_start(x0, y0)
        s.solve()
        info = s.info
        self.iterations = info.iter
        status = self.osqp_status = int(info.status_val)
        if info.rho_updates:
            self.rho = self._solver_rho = float(s.get_settings().rho)
        if status == _SOLVED:
            code = QP_SOLVED
        elif status in _INACCURATE:
            code = QP_INACCURATE
        else:
            return QP_FAILED
        sol = s.solution
        x, y = sol.x, sol.y
        if not (math.isfinite(x @ x) and math.isfinite(y @ y)):
            return QP_FAILED
        self.x[:] = x
        self.y[:] = y
        return code
