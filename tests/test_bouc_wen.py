"""Bouc-Wen hysteresis: exact integration, κ, h_0, loop width (docs/model.md §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stage6dof.plant_model.bouc_wen import (
    BoucWen,
    BoucWenCoefficients,
    advance_h,
    initial_state,
    loop_gain,
    loop_width,
    periodic_loop,
)
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant

P = load_parameters()
C = BoucWenCoefficients.from_params(P)


def _reference(h0: float, v_path: list[float], c: BoucWenCoefficients) -> list[float]:
    """h at each vertex of a piecewise-monotone path by solve_ivp in V (DOP853, rtol 1e-12)."""
    out, h = [], h0
    for va, vb in zip(v_path[:-1], v_path[1:], strict=True):
        s = 1.0 if vb > va else -1.0

        def rhs(_v: float, y: np.ndarray, s: float = s) -> list[float]:
            # dh/dV = α − β sgn(dV) h − γ |h|   (continuous in h, so a high-order RK is fine)
            return [c.alpha - c.beta * s * y[0] - c.gamma * abs(y[0])]

        sol = solve_ivp(rhs, (va, vb), [h], method="DOP853", rtol=1e-13, atol=1e-14)
        h = float(sol.y[0, -1])
        out.append(h)
    return out


@pytest.mark.parametrize(
    "coeffs", [(0.30, 0.030, 0.010), (0.30, 0.010, 0.030), (0.30, 0.02, 0.02), (0.5, 0.0, 0.0), (0.0, 0.03, 0.01)]
)
def test_exact_integration_matches_fine_reference(coeffs: tuple[float, float, float]) -> None:
    c = BoucWenCoefficients(*coeffs)
    path = [0.0, 100.0, 30.0, 70.0, 10.0, 55.0, 54.0, 90.0, 0.0]
    h_start = 2.0 if coeffs[0] == 0.0 else 0.0  # with α = 0, start off zero so h has something to do
    ref = _reference(h_start, path, c)
    h, got = h_start, []
    for va, vb in zip(path[:-1], path[1:], strict=True):
        h = advance_h(h, vb - va, c)
        got.append(h)
    scale = max(1.0, max(abs(x) for x in ref))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * scale)
    # rate independence: the same path cut into 1000 monotone pieces gives the same h
    h2 = h_start
    for va, vb in zip(path[:-1], path[1:], strict=True):
        for dv in np.diff(np.linspace(va, vb, 1001)):
            h2 = advance_h(h2, float(dv), c)
    assert h2 == pytest.approx(got[-1], abs=1e-11 * scale)


def test_zero_crossing_split() -> None:
    """From h_s < 0 rising: h reaches 0 at V_s + ln(1 − λ h_s/α)/λ and continues with λ = β + γ."""
    lam = C.beta - C.gamma
    h_s = -5.0
    dv0 = math.log(1 - lam * h_s / C.alpha) / lam
    assert advance_h(h_s, dv0, C) == pytest.approx(0.0, abs=1e-12)
    after = advance_h(h_s, dv0 + 3.0, C)
    assert after == pytest.approx(advance_h(0.0, 3.0, C), abs=1e-12)
    assert after > 0


def test_no_jump_for_a_microvolt() -> None:
    for h_s in (-7.0, -0.3, 0.0, 0.4, 6.0):
        for dv in (-30.0, -1e-3, 1e-3, 0.7, 25.0):
            a, b = advance_h(h_s, dv, C), advance_h(h_s, dv + 1e-6, C)
            assert abs(b - a) <= 1e-6  # |dh/dV| ≤ α + (β + γ)|h| < 1 here
    # exactly at the zero crossing: both sides of it within O(µV)
    lam = C.beta - C.gamma
    dv0 = math.log(1 - lam * (-5.0) / C.alpha) / lam
    assert abs(advance_h(-5.0, dv0 + 1e-6, C) - advance_h(-5.0, dv0 - 1e-6, C)) <= 2e-6 * C.alpha * 1.01


def test_plant_response_to_a_microvolt_is_small() -> None:
    p = P.with_values(noise=False, quantisation=False)
    a, b = StagePlant(p), StagePlant(p)
    rng = np.random.default_rng(3)
    for _ in range(300):
        v = 50 + 20 * rng.standard_normal(6)
        a.step(v, 1e-4)
        b.step(v, 1e-4)
    v = np.full(6, 61.0)
    dv = np.zeros(6)
    dv[3] = 1e-6
    for _ in range(20):
        a.step(v, 1e-4)
        b.step(v + dv, 1e-4)
    diff = np.max(np.abs(a.leg_elongations - b.leg_elongations))
    assert 0 < diff < 1e-6 * P.actuator.d_e * 3  # O(1 µV) of free stroke, no jump


def test_kappa_and_h0() -> None:
    h0 = initial_state(C, P.actuator.V_min, P.actuator.V_bias)
    kappa = loop_gain(C, P.actuator.V_min, P.actuator.V_max)
    assert h0 == pytest.approx(6.485, abs=5e-4)
    assert kappa == pytest.approx(100 / 85.60, rel=1e-4)
    assert kappa == pytest.approx(1.168, abs=5e-4)
    lo, hi = periodic_loop(C, P.actuator.V_min, P.actuator.V_max)
    assert hi - lo == pytest.approx(100 - 85.60, abs=0.01)
    assert advance_h(advance_h(lo, 100.0, C), -100.0, C) == pytest.approx(lo, abs=1e-12)  # periodic


def test_loop_width_one_hertz_sampled() -> None:
    """A 1 Hz 0-100 V sine sampled at 10 kHz: loop width (loop_width's definition) 10-15 %."""
    bw = BoucWen.from_params(P)
    kappa, h0 = loop_gain(C, P.actuator.V_min, P.actuator.V_max), initial_state(C, P.actuator.V_min, P.actuator.V_bias)
    t = np.arange(0, 4.0, 1e-4)
    v = 50.0 - 50.0 * np.cos(2 * np.pi * t)  # starts at 0 V: ramps up, down, … (rate-independent)
    bw.h = [0.0] * 6
    ys = np.empty_like(v)
    prev = v[0]
    for k, vk in enumerate(v):
        h = bw.advance([prev] * 6, [vk] * 6)[0]
        ys[k] = kappa * ((vk - P.actuator.V_bias) - (h - h0))
        prev = vk
    last = t >= 3.0
    tv, yv = v[last], ys[last]
    up = np.diff(np.r_[tv[0] - 1, tv]) > 0
    grid = np.linspace(1, 99, 981)
    va, ya = tv[up], yv[up]
    vd, yd = tv[~up][::-1], yv[~up][::-1]
    gap = np.interp(grid, vd, yd) - np.interp(grid, va, ya)
    span = yv.max() - yv.min()
    width = 100 * gap.max() / span
    assert 10.0 <= width <= 15.0
    assert width == pytest.approx(loop_width(C, P.actuator.V_min, P.actuator.V_max), abs=0.05)
    assert loop_width(C, P.actuator.V_min, P.actuator.V_max) == pytest.approx(12.3, abs=0.05)
    assert span == pytest.approx(100.0, rel=1e-3)  # κ makes the loop span 100 V-equivalent


def test_zero_coefficients_equal_hysteresis_off_bit_for_bit() -> None:
    zero = P.with_values(bw_alpha=0.0, bw_beta=0.0, bw_gamma=0.0)
    off = P.with_values(hysteresis=False)
    a, b = StagePlant(zero, seed=7), StagePlant(off, seed=7)
    assert a.kappa == 1.0 and a.h0 == 0.0
    rng = np.random.default_rng(0)
    for _ in range(400):
        v = 50 + 40 * rng.standard_normal(6)
        qa, ma = a.step(v, 1e-4)
        qb, mb = b.step(v, 1e-4)
        assert np.array_equal(qa, qb) and np.array_equal(ma, mb)
    assert np.any(qa != 0)


def test_hysteresis_changes_the_response() -> None:
    """The switch does something: a 0 → 100 → 50 V history leaves a remanent offset."""
    on, off = (
        StagePlant(P.with_values(noise=False, creep=False)),
        StagePlant(P.with_values(noise=False, creep=False, hysteresis=False)),
    )
    for v in [100.0] * 300 + [50.0] * 600:
        on.step(np.full(6, v), 1e-4)
        off.step(np.full(6, v), 1e-4)
    assert np.max(np.abs(off.leg_elongations)) < 1e-10
    assert np.min(np.abs(on.leg_elongations[3:])) > 0.1e-6  # legs 4-6 remanent elongation
