"""The DMPC's design model: the nominal linear plant at Ts, in leg space (docs/model.md §5).

``x_m(k+1) = A_m x_m(k) + B_m u(k)``, ``y(k) = C_m x_m(k)`` with

- the 12 plant states ``s·[q; q']`` (``s = output_scale``: µm, µm/s), docs/model.md §2,
- optionally six amplifier low-pass states (first order at ``amp_cutoff_hz``, V, §4),
  discretised together with the plant (ZOH of the augmented continuous system),
- optionally ``loop_delay_samples`` blocks of six input-delay states (V): the command
  reaches the amplifier/plant that many samples late,

input ``u``: the six leg voltages about bias (V), output ``y = s T q`` (µm). The loop
timing is docs/interfaces.md §1: y(k) is measured at sample k, u(k) acts over [k, k+1), so the
model has no feed-through (``C_m B_m`` is the one-step ZOH response).
``E_m`` is the input matrix at the plant's (or amplifier's) input, where the observer's
integrating input disturbance enters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..plant_model.dynamics import StageDynamics, zoh
from ..plant_model.parameters import StageParameters

__all__ = ["DesignModel", "design_model", "zoh"]


@dataclass(frozen=True)
class DesignModel:
    """Discrete leg-space design model (see module docstring)."""

    Ts: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E: np.ndarray
    n_plant: int
    n_amp: int
    n_delay: int

    @property
    def n(self) -> int:
        return self.A.shape[0]


def design_model(
    params: StageParameters,
    Ts: float,
    output_scale: float = 1.0,
    amplifier: bool = False,
    amp_cutoff_hz: float | None = None,
    delay_samples: int = 0,
) -> DesignModel:
    """Build the design model of docs/model.md §5 for step ``Ts`` (see the module docstring).

    Without amplifier and delay the plant block is ``StageDynamics.discrete(Ts)`` (the
    same exact ZOH the plant uses), states scaled by ``output_scale``.
    """
    dyn = StageDynamics(params)
    T = dyn.T
    s = float(output_scale)
    if amplifier:
        wc = 2 * np.pi * (params.amplifier.amp_cutoff_hz if amp_cutoff_hz is None else amp_cutoff_hz)
        Ac, Bc = dyn.continuous
        Aa = np.zeros((18, 18))
        Aa[:12, :12] = Ac
        Aa[:12, 12:] = Bc * s  # amplifier output (V) drives the scaled plant
        Aa[12:, 12:] = -wc * np.eye(6)
        Ba = np.zeros((18, 6))
        Ba[12:, :] = wc * np.eye(6)
        Ap, Bp = zoh(Aa, Ba, Ts)
        n_amp = 6
    else:
        d = dyn.discrete(Ts)
        Ap, Bp = d.Ad.copy(), d.Bd * s
        n_amp = 0
    n_p = Ap.shape[0]
    Cp = np.zeros((6, n_p))
    Cp[:, :6] = T
    nd = 6 * int(delay_samples)
    n = n_p + nd
    A = np.zeros((n, n))
    A[:n_p, :n_p] = Ap
    B = np.zeros((n, 6))
    E = np.zeros((n, 6))
    E[:n_p] = Bp
    if nd:
        # z_1(k+1) = u(k), z_j(k+1) = z_{j-1}(k); the plant block is driven by z_d
        A[:n_p, n - 6 :] = Bp
        B[n_p : n_p + 6] = np.eye(6)
        for j in range(1, int(delay_samples)):
            A[n_p + 6 * j : n_p + 6 * j + 6, n_p + 6 * (j - 1) : n_p + 6 * j] = np.eye(6)
    else:
        B[:] = Bp
    C = np.zeros((6, n))
    C[:, :n_p] = Cp
    return DesignModel(Ts, A, B, C, E, 12, n_amp, nd)
