"""Stability margins of the leg-space PI loops and the margins tuning (docs/model.md §5, PID).

Loop timing (docs/interfaces.md §1): the pose is measured at sample k and u(k) applied over
[k, k+1), so the plant is the exact-ZOH discrete model ``G(z) = C (zI − A)⁻¹ B`` (legs per
volt, no feed-through, optionally with the amplifier low-pass), times ``z^−d`` for
``d = loop_delay_samples`` extra samples. The PI law ``u(k) = u(k−1) + k_i Ts e(k) +
k_p (e(k) − e(k−1))`` is ``K(z) = k_i Ts z/(z − 1) + k_p (1 − z⁻¹)``.

The loop is broken at one leg i with the other five closed:
``l_i = Lo_ii − Lo_io (I + Lo_oo)⁻¹ Lo_oi``, ``Lo = diag(K) G``. Its response on a dense
grid becomes a python-control FRD, and ``control.stability_margins`` on that FRD gives
the margins (we found the state-space route unreliable for this 30-state loop).

"f Hz" means ``k_i = 2π f / g_ii``, g_ii the leg's own DC gain including its k_amp trim.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import control
import numpy as np

from ..plant_model.dynamics import StageDynamics
from ..plant_model.parameters import StageParameters
from .design_model import design_model

__all__ = ["LegMargins", "leg_dc_gains", "plant_response", "broken_loop", "leg_margins", "margins_tuning"]


@dataclass(frozen=True)
class LegMargins:
    """Per-leg margins with the loop broken at that leg (others closed)."""

    gain_margin_db: tuple[float, ...]
    phase_margin_deg: tuple[float, ...]
    phase_crossover_hz: tuple[float, ...]
    gain_crossover_hz: tuple[float, ...]
    stable: bool

    def satisfies(self, gm_db: float, pm_deg: float, legs: range | tuple = range(6)) -> bool:
        """All listed legs keep at least ``gm_db`` and ``pm_deg``, and the closed loop is stable."""
        return self.stable and all(self.gain_margin_db[i] >= gm_db and self.phase_margin_deg[i] >= pm_deg for i in legs)


def leg_dc_gains(params: StageParameters) -> np.ndarray:
    """g_ii: each leg's own DC elongation per volt (m/V), k_amp included (docs/model.md §3, §5)."""
    dyn = StageDynamics(params)
    return np.diag(dyn.T @ dyn.static_gain).copy()


def frequency_grid(Ts: float, points: int = 1500) -> np.ndarray:
    """Log grid, Hz, from 1 Hz to just below Nyquist."""
    return np.logspace(0.0, math.log10(0.9995 / (2 * Ts)), points)


def plant_response(
    params: StageParameters, Ts: float, freqs_hz: np.ndarray, amplifier: bool, amp_cutoff_hz: float, delay: int
) -> np.ndarray:
    """``z^−d G(z)`` at ``z = e^{jωTs}``: (N, 6, 6) complex, legs (m) per volt."""
    dm = design_model(params, Ts, 1.0, amplifier, amp_cutoff_hz, 0)
    z = np.exp(1j * 2 * np.pi * np.asarray(freqs_hz) * Ts)
    n = dm.n
    M = z[:, None, None] * np.eye(n)[None] - dm.A[None]
    X = np.linalg.solve(M, np.broadcast_to(dm.B, (len(z), n, 6)).astype(complex))
    G = dm.C[None] @ X
    return G * (z ** (-int(delay)))[:, None, None]


def _controller_response(k_i: np.ndarray, k_p: np.ndarray, Ts: float, z: np.ndarray) -> np.ndarray:
    zi = 1.0 / z
    return k_i[None, :] * Ts / (1.0 - zi[:, None]) + k_p[None, :] * (1.0 - zi[:, None])


def broken_loop(G: np.ndarray, K: np.ndarray, leg: int) -> np.ndarray:
    """``l_i = Lo_ii − Lo_io (I + Lo_oo)⁻¹ Lo_oi`` with ``Lo = diag(K) G`` (per frequency)."""
    Lo = K[:, :, None] * G
    o = [j for j in range(6) if j != leg]
    Loo = Lo[:, o][:, :, o]
    Loi = Lo[:, o, leg][:, :, None]
    Lio = Lo[:, leg, o][:, None, :]
    X = np.linalg.solve(np.eye(5)[None] + Loo, Loi)
    return Lo[:, leg, leg] - (Lio @ X)[:, 0, 0]


def leg_margins(G: np.ndarray, freqs_hz: np.ndarray, k_i: np.ndarray, k_p: np.ndarray, Ts: float) -> LegMargins:
    """Margins of every leg for gains ``k_i``/``k_p`` on the precomputed plant response."""
    z = np.exp(1j * 2 * np.pi * freqs_hz * Ts)
    K = _controller_response(np.asarray(k_i, float), np.asarray(k_p, float), Ts, z)
    omega = 2 * np.pi * freqs_hz
    gms, pms, wpcs, wgcs = [], [], [], []
    for leg in range(6):
        li = broken_loop(G, K, leg)
        if not np.any(np.abs(li) > 0):
            gms.append(math.inf)
            pms.append(math.inf)
            wpcs.append(math.nan)
            wgcs.append(math.nan)
            continue
        frd = control.FRD(li, omega, smooth=True)
        gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(frd, returnall=True)
        gm, pm, wpc, wgc = (np.atleast_1d(np.asarray(a, float)) for a in (gm, pm, wpc, wgc))
        if gm.size:
            i = int(np.argmin(gm))
            gms.append(20 * math.log10(gm[i]) if gm[i] > 0 else -math.inf)
            wpcs.append(wpc[i] / (2 * math.pi))
        else:
            gms.append(math.inf)
            wpcs.append(math.nan)
        if pm.size:
            i = int(np.argmin(np.abs(pm)))
            pms.append(float(pm[i]))
            wgcs.append(wgc[i] / (2 * math.pi))
        else:
            pms.append(math.inf)
            wgcs.append(math.nan)
    stable = all(g > 0 for g in gms) and all(p > 0 for p in pms)
    return LegMargins(tuple(gms), tuple(pms), tuple(wpcs), tuple(wgcs), stable)


def gains_from_hz(g_ii: np.ndarray, f_in: float, f_out: float) -> np.ndarray:
    """``k_i = 2π f / g_ii`` with f_in on legs 1-3, f_out on legs 4-6."""
    f = np.array([f_in] * 3 + [f_out] * 3)
    return 2 * np.pi * f / g_ii


def _grid_margins(li: np.ndarray) -> tuple[float, float]:
    """Fast margins on the grid itself (linear interpolation between grid points): the
    search's inner test; the reported margins come from ``control.stability_margins``."""
    re, im = li.real, li.imag
    gm = math.inf
    idx = np.nonzero(np.diff(np.sign(im)) != 0)[0]
    for i in idx:
        t = im[i] / (im[i] - im[i + 1])
        x = re[i] + t * (re[i + 1] - re[i])
        if x < 0:
            gm = min(gm, -1.0 / x)
    mag = np.abs(li)
    pm = math.inf
    idx = np.nonzero(np.diff(np.sign(mag - 1.0)) != 0)[0]
    for i in idx:
        t = (mag[i] - 1.0) / (mag[i] - mag[i + 1])
        c = li[i] + t * (li[i + 1] - li[i])
        p = (math.degrees(math.atan2(c.imag, c.real)) % 360.0) - 180.0
        pm = min(pm, abs(p)) if p > 0 else min(pm, p)
    return (20 * math.log10(gm) if math.isfinite(gm) else math.inf), pm


@functools.lru_cache(maxsize=32)
def _tuning_cached(
    params: StageParameters, Ts: float, amplifier: bool, amp_cutoff_hz: float, delay: int, gm_db: float, pm_deg: float
) -> tuple[float, float, LegMargins]:
    freqs = frequency_grid(Ts, 4000)
    G = plant_response(params, Ts, freqs, amplifier, amp_cutoff_hz, delay)
    z = np.exp(1j * 2 * np.pi * freqs * Ts)
    g = leg_dc_gains(params)
    kp = np.zeros(6)

    def ok(f_in: float, f_out: float, legs: range) -> bool:
        K = _controller_response(gains_from_hz(g, f_in, f_out), kp, Ts, z)
        for leg in legs:
            gm, pm = _grid_margins(broken_loop(G, K, leg))
            if not (gm >= gm_db and pm >= pm_deg):
                return False
        return True

    def highest(fixed: float, inner: bool) -> float:
        """Scan upward (×1.1) to the first failure, then bisect: the top of the feasible
        interval that starts at low gain (feasibility need not be monotone with delay).
        The test checks the group's own legs, the other group closed at ``fixed``."""
        legs = range(0, 3) if inner else range(3, 6)

        def test(f: float) -> bool:
            return ok(f, fixed, legs) if inner else ok(fixed, f, legs)

        lo = 0.5
        if not test(lo):
            return 0.0
        hi = lo * 1.1
        while test(hi):
            lo, hi = hi, hi * 1.1
            if hi > 0.5 / Ts:
                return lo
        while hi / lo > 1.0005:
            mid = math.sqrt(lo * hi)
            if test(mid):
                lo = mid
            else:
                hi = mid
        return lo

    # each group at the highest gain its own legs allow with the other group closed,
    # alternated to a fixed point, then both scaled back until all six legs pass.
    f_in, f_out = 0.5, 0.5
    for _ in range(4):
        f_in_new = highest(f_out, True)
        f_out_new = highest(f_in_new, False)
        done = abs(f_in_new - f_in) < 1e-3 * f_in and abs(f_out_new - f_out) < 1e-3 * f_out
        f_in, f_out = f_in_new, f_out_new
        if done:
            break
    # confirmed by python-control's stability_margins on the FRD (back off if it disagrees)
    for _ in range(400):
        if not ok(f_in, f_out, range(6)):
            f_in, f_out = f_in * 0.998, f_out * 0.998
            continue
        margins = margins_for(params, Ts, gains_from_hz(g, f_in, f_out), None, delay, amplifier, amp_cutoff_hz)
        if margins.satisfies(gm_db, pm_deg):
            return f_in, f_out, margins
        f_in, f_out = f_in * 0.998, f_out * 0.998
    raise RuntimeError("margins tuning: no gains found that keep the required margins")


def margins_tuning(
    params: StageParameters,
    Ts: float,
    delay: int = 0,
    amplifier: bool = True,
    amp_cutoff_hz: float = 4000.0,
    gm_db: float = 6.0,
    pm_deg: float = 45.0,
) -> tuple[float, float, LegMargins]:
    """Highest integral bandwidths (f_in for legs 1-3, f_out for legs 4-6, Hz) keeping
    ``gm_db``/``pm_deg`` at every leg (loop broken there, five closed); cached."""
    return _tuning_cached(
        params, float(Ts), bool(amplifier), float(amp_cutoff_hz), int(delay), float(gm_db), float(pm_deg)
    )


def margins_for(
    params: StageParameters,
    Ts: float,
    k_i: np.ndarray,
    k_p: np.ndarray | None = None,
    delay: int = 0,
    amplifier: bool = True,
    amp_cutoff_hz: float = 4000.0,
) -> LegMargins:
    """Margins of given gains (V/(m s), V/m) on the model loop with ``delay`` extra samples."""
    freqs = frequency_grid(Ts)
    G = _response_cached(params, float(Ts), bool(amplifier), float(amp_cutoff_hz), int(delay))
    kp = np.zeros(6) if k_p is None else np.asarray(k_p, float)
    return leg_margins(G, freqs, np.asarray(k_i, float), kp, Ts)


@functools.lru_cache(maxsize=32)
def _response_cached(
    params: StageParameters, Ts: float, amplifier: bool, amp_cutoff_hz: float, delay: int
) -> np.ndarray:
    return plant_response(params, Ts, frequency_grid(Ts), amplifier, amp_cutoff_hz, delay)
