"""PEA creep: ``1 + Σ w_i/(τ_i s + 1)`` on each leg's free-strain deviation (docs/model.md §4).

The input is the leg's voltage-equivalent drive about home (the hysteretic
``κ[(V − V_b) − (h − h_0)]``, or ``V − V_b`` with hysteresis off); the output is that
drive plus the four lag states ``c_i`` (``τ_i c_i' = w_i u − c_i``). The states start at
steady state at V_b, i.e. 0. DC gain ``1 + Σ w_i`` (1.04, deliberate).

:func:`creep_state_space` gives the lags as a continuous LTI block, which the plant
appends to the structure's state so that one exact ZOH covers both (the structure then
sees ``u + Σ c_i(t)`` with ``c_i(t)`` evolving inside the step, not a held value).
"""

from __future__ import annotations

import numpy as np

from .parameters import StageParameters

__all__ = ["creep_state_space", "with_creep"]


def creep_state_space(p: StageParameters, legs: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous ``c' = A c + B u``, summed contribution ``S c`` per leg.

    State order: leg-major, ``c[leg * n + i]`` for lag i. Returns (A, B, S) with A
    (6n × 6n) diagonal ``−1/τ_i``, B (6n × 6) ``w_i/τ_i``, S (6 × 6n) the per-leg sums.
    """
    tau = np.asarray(p.creep.creep_tau, dtype=float)
    w = np.asarray(p.creep.creep_weight, dtype=float)
    n = tau.size
    A = np.kron(np.eye(legs), np.diag(-1.0 / tau))
    B = np.kron(np.eye(legs), (w / tau).reshape(n, 1))
    S = np.kron(np.eye(legs), np.ones((1, n)))
    return A, B, S


def with_creep(A_c: np.ndarray, B_c: np.ndarray, p: StageParameters) -> tuple[np.ndarray, np.ndarray]:
    """The structure ``x' = A_c x + B_c u`` with the creep lags appended: the plant's LTI block.

    State ``[x; c]``: the structure sees ``u + S c`` (the drive plus the lags' sum per leg),
    the lags ``c' = A_cr c + B_cr u`` (:func:`creep_state_space`).
    """
    A_cr, B_cr, S = creep_state_space(p)
    n_s, n_c = A_c.shape[0], A_cr.shape[0]
    A = np.zeros((n_s + n_c, n_s + n_c))
    A[:n_s, :n_s] = A_c
    A[:n_s, n_s:] = B_c @ S
    A[n_s:, n_s:] = A_cr
    return A, np.vstack([B_c, B_cr])
