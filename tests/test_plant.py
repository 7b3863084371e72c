"""StagePlant: determinism, snapshots, loop timing, steps, sensors (docs/model.md §4; docs/interfaces.md §1, §4)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from stage6dof.plant_model.sensors import ROTATIONS, TRANSLATIONS, misalignment_matrix

P = load_parameters()  # every effect on
OFF = P.with_values(hysteresis=False, creep=False, amplifier=False, noise=False, quantisation=False, misalignment=False)


def _drive(plant: StagePlant, n: int, seed: int = 0, step_s: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    qs, ms = [], []
    for _ in range(n):
        q, m = plant.step(50 + 30 * rng.standard_normal(6), step_s)
        qs.append(q)
        ms.append(m)
    return np.array(qs), np.array(ms)


def test_initial_outputs() -> None:
    pl = StagePlant(P, seed=1)
    assert np.array_equal(pl.pose_true, np.zeros(6))
    assert np.array_equal(pl.leg_elongations, np.zeros(6))
    assert np.all(np.abs(pl.pose_measured) < 6 * np.array(P.sensor.noise_sigma) + 1e-15)
    assert np.any(pl.pose_measured != 0)  # the t0 sample carries noise
    assert pl.time == 0.0


def test_same_seed_same_run_different_seed_different_noise() -> None:
    q1, m1 = _drive(StagePlant(P, seed=5), 300)
    q2, m2 = _drive(StagePlant(P, seed=5), 300)
    q3, m3 = _drive(StagePlant(P, seed=6), 300)
    assert np.array_equal(q1, q2) and np.array_equal(m1, m2)
    assert np.array_equal(q1, q3)  # the noise does not feed the stage
    assert not np.array_equal(m1, m3)
    pl = StagePlant(P, seed=5)
    _drive(pl, 50)
    pl.reset()
    q4, m4 = _drive(pl, 300)
    assert np.array_equal(q4, q1) and np.array_equal(m4, m1)


def test_snapshot_restore_every_effect_on() -> None:
    pl = StagePlant(P, seed=3)
    _drive(pl, 700, seed=1)  # past one noise block refill
    snap = pickle.loads(pickle.dumps(pl.snapshot()))
    t_snap = pl.time
    qa, ma = _drive(pl, 400, seed=2)
    pl.restore(snap)
    assert pl.time == t_snap
    qb, mb = _drive(pl, 400, seed=2)
    assert np.array_equal(qa, qb) and np.array_equal(ma, mb)
    fresh = StagePlant(P, seed=99)
    fresh.restore(snap)
    qc, mc = _drive(fresh, 400, seed=2)
    assert np.array_equal(qa, qc) and np.array_equal(ma, mc)
    with pytest.raises(ValueError, match="linear states"):
        StagePlant(OFF).restore(snap)


def test_loop_timing_one_step_zoh_response() -> None:
    """docs/interfaces.md §1: a step commanded at sample k moves the pose first at k+1, by the Bd column."""
    pl = StagePlant(OFF)
    bias = np.full(6, P.actuator.V_bias)
    for _ in range(5):
        q, _ = pl.step(bias, 1e-4)
        assert np.array_equal(q, np.zeros(6))
    v = bias.copy()
    v[0] += 10.0
    q, m = pl.step(v, 1e-4)  # applied over [t_k, t_k+1): q is the pose at t_k+1
    Bd = StageDynamics(P).discrete(1e-4).Bd
    np.testing.assert_allclose(q, 10.0 * Bd[:6, 0], rtol=1e-12, atol=1e-30)
    assert np.all(q[[1, 2]] != 0)
    assert np.array_equal(m, q)  # no sensor effects


def test_ten_volts_on_leg1_settles() -> None:
    pl = StagePlant(OFF)
    v = np.full(6, P.actuator.V_bias)
    v[0] += 10.0
    for _ in range(3000):
        q, _ = pl.step(v, 1e-4)
    assert q[2] == pytest.approx(8.98e-6, rel=0.002)
    assert q[1] == pytest.approx(0.652e-6, rel=0.002)
    np.testing.assert_allclose(q, StageDynamics(P).static_gain[:, 0] * 10, rtol=1e-6, atol=1e-15)


def test_long_step_equals_ten_short_ones() -> None:
    """A 1e-3 s step runs on 10 sub-steps of 1e-4 s: the same arithmetic as ten 1e-4 steps.

    Tolerance 1e-12 of the motion: only the order of floating-point sums may differ (the
    sub-steps use [Ad | Bd], the output step the fused matrix with the sensor rows).
    """
    for p in (P.with_values(noise=False), OFF.with_values(creep=True, hysteresis=True)):
        a, b = StagePlant(p), StagePlant(p)
        rng = np.random.default_rng(4)
        for _ in range(300):
            v = 50 + 30 * rng.standard_normal(6)
            qa, _ = a.step(v, 1e-3)
            for _ in range(10):
                qb, _ = b.step(v, 1e-4)
            np.testing.assert_allclose(qa, qb, rtol=0, atol=1e-12 * 1e-4)
        assert np.max(np.abs(qa)) > 1e-6
        assert a.time == pytest.approx(b.time, rel=1e-12)


def test_short_steps_compose_exactly_without_realism() -> None:
    a, b = StagePlant(OFF), StagePlant(OFF)
    v = np.full(6, 50.0) + np.array([5, -3, 2, 8, -1, 4.0])
    for _ in range(50):
        for _ in range(10):
            qa, _ = a.step(v, 1e-5)
        qb, _ = b.step(v, 1e-4)
    np.testing.assert_allclose(qa, qb, rtol=1e-9, atol=1e-18)
    pl = StagePlant(P)
    for _ in range(100):
        q, m = pl.step(v, 1e-5)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(m))


def test_noise_std_per_axis() -> None:
    p = P.with_values(misalignment=False, quantisation=False)
    for step_s in (1e-4, 1e-5):  # σ per output sample whatever the step
        pl = StagePlant(p, seed=11)
        meas = np.array([pl.step(np.full(6, P.actuator.V_bias), step_s)[1] for _ in range(4000)])
        err = meas - np.zeros(6)  # the stage stays at home
        np.testing.assert_allclose(err.std(axis=0), P.sensor.noise_sigma, rtol=0.06)
        np.testing.assert_allclose(err.mean(axis=0), 0, atol=4 * np.max(P.sensor.noise_sigma) / np.sqrt(4000))


def test_quantiser_lsb() -> None:
    p = P.with_values(noise=False, misalignment=False)
    pl = StagePlant(p)
    lsb = 2 * np.array(P.sensor.quant_half_range) / 2**P.sensor.quant_bits
    np.testing.assert_allclose(lsb[[0, 1, 5]], 0.305e-9, rtol=0.002)
    np.testing.assert_allclose(lsb[2], 6.1e-9, rtol=0.002)
    np.testing.assert_allclose(lsb[[3, 4]], 3.05e-9, rtol=0.002)
    v = np.full(6, 50.0) + np.array([3.3, -2.1, 1.7, 4.4, -3.9, 2.2])
    for _ in range(200):
        q, m = pl.step(v, 1e-4)
    codes = m / lsb
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-6)
    assert np.all(np.abs(m - q) <= lsb / 2 * (1 + 1e-9))
    assert np.any(m != q)
    # clipped at the ends of the range: a 100 V X-ward drive leaves ±10 µm of the quantiser
    big = StagePlant(p.with_values(quant_half_range=[1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9]))
    q, m = big.step(v, 1e-4)
    for _ in range(100):
        q, m = big.step(v, 1e-4)
    top = 1e-9 * (2**15 - 1) / 2**15
    assert np.all((m <= top * (1 + 1e-12)) & (m >= -1e-9 * (1 + 1e-12)))
    assert np.any(np.isclose(m, top)) or np.any(np.isclose(m, -1e-9))


def test_misalignment_fixed_by_seed_within_one_percent() -> None:
    E = misalignment_matrix(P) - np.eye(6)
    assert np.array_equal(E, misalignment_matrix(load_parameters()) - np.eye(6))
    assert np.max(np.abs(E)) <= P.sensor.misalignment_max
    assert np.max(np.abs(E)) > 0.3 * P.sensor.misalignment_max
    inside = np.zeros((6, 6), dtype=bool)
    for block in (TRANSLATIONS, ROTATIONS):
        inside[np.ix_(block, block)] = True
    np.fill_diagonal(inside, False)
    assert np.all(E[~inside] == 0) and np.all(E[inside] != 0)
    other = misalignment_matrix(P.with_values(misalignment_seed=P.sensor.misalignment_seed + 1))
    assert not np.array_equal(other, E + np.eye(6))
    # the plant applies it: measured = (I + E) q with noise and quantisation off
    p = P.with_values(noise=False, quantisation=False)
    pl_a, pl_b = StagePlant(p, seed=0), StagePlant(p, seed=1)  # the plant seed does not move it
    qa, ma = _drive(pl_a, 50)
    qb, mb = _drive(pl_b, 50)
    np.testing.assert_allclose(ma, qa @ (np.eye(6) + E).T, rtol=1e-9, atol=1e-20)
    assert np.array_equal(ma, mb)
    assert np.array_equal(misalignment_matrix(P.with_values(misalignment=False)), np.eye(6))


def test_non_finite_volts_raise_naming_the_leg() -> None:
    pl = StagePlant(P)
    v = np.full(6, 50.0)
    v[2] = np.nan
    with pytest.raises(ValueError, match=r"leg 3 .*nan"):
        pl.step(v, 1e-4)
    v[2], v[5] = 50.0, np.inf
    with pytest.raises(ValueError, match=r"leg 6 .*inf"):
        pl.step(v, 1e-4)
    with pytest.raises(ValueError, match="6 leg voltages"):
        pl.step([50.0] * 5, 1e-4)
    with pytest.raises(ValueError, match="step_s"):
        pl.step([50.0] * 6, 0.0)
    assert pl.time == 0.0


def test_clip_zero_to_hundred_volts() -> None:
    for p in (P.with_values(noise=False), OFF):
        pl, ref = StagePlant(p), StagePlant(p)
        cmd = np.array([150.0, -50.0, 1e6, -1e6, 100.0, 0.0])
        for _ in range(500):
            q, _ = pl.step(cmd, 1e-4)
            qr, _ = ref.step(np.clip(cmd, 0.0, 100.0), 1e-4)
            assert np.all((pl.pea_voltages >= 0.0) & (pl.pea_voltages <= 100.0))
        assert np.array_equal(q, qr)
        np.testing.assert_array_equal(pl.pea_voltages, [100.0, 0.0, 100.0, 0.0, 100.0, 0.0])


def test_amplifier_slew_and_low_pass() -> None:
    """A 50 → 100 V step: legs 1-3 slew at 37 V/ms, legs 4-6 at 17 V/ms (docs/model.md §4)."""
    pl = StagePlant(P.with_values(noise=False))
    v = np.full(6, 100.0)
    pl.step(v, 1e-4)
    np.testing.assert_allclose(pl.pea_voltages - 50.0, [3.7] * 3 + [1.7] * 3, rtol=1e-12)
    for _ in range(200):
        pl.step(v, 1e-4)
    np.testing.assert_allclose(pl.pea_voltages, 100.0, atol=1e-9)
    small = StagePlant(P.with_values(noise=False))
    small.step(np.full(6, 50.1), 1e-4)  # below the slew limit: first-order low-pass at 4 kHz
    np.testing.assert_allclose(small.pea_voltages - 50.0, 0.1 * (1 - np.exp(-2 * np.pi * 4000 * 1e-4)), rtol=1e-9)


def test_creep_grows_slowly() -> None:
    """Creep (docs/model.md §4): after a step the strain keeps growing; DC gain 1 + Σw = 1.04."""
    p = P.with_values(noise=False, hysteresis=False, amplifier=False)
    pl = StagePlant(p)
    v = np.full(6, 50.0)
    v[5] = 60.0
    for _ in range(1000):  # 0.1 s: the structure has settled, the 0.1 s lag has done 63 %
        pl.step(v, 1e-4)
    d_early = pl.leg_elongations[5]
    pl.step(v, 5.0)  # one long step (50 000 internal sub-steps)
    d_late = pl.leg_elongations[5]
    lin = (StageDynamics(p).T @ StageDynamics(p).static_gain[:, 5] * 10)[5]
    assert lin * 1.004 < d_early < lin * 1.012
    assert lin * 1.02 < d_late < lin * 1.04


def test_the_plant_applies_the_amplifier_and_creep_laws() -> None:
    """The plant's fused step applies the amplifier law (docs/model.md §4: clip, low-pass, slew, clip) with
    the coefficients :class:`Amplifier` supplies, and the creep lags exactly for a held drive."""
    from stage6dof.plant_model.amplifier import Amplifier

    p = P.with_values(noise=False)
    pl, amp = StagePlant(p), Amplifier(p)
    a, ds = amp.coefficients(1e-4)
    assert a == pytest.approx(np.exp(-2 * np.pi * p.amplifier.amp_cutoff_hz * 1e-4), rel=1e-15)
    lp, out = [p.actuator.V_bias] * 6, [p.actuator.V_bias] * 6
    rng = np.random.default_rng(8)
    for _ in range(300):
        v = 50 + 40 * rng.standard_normal(6)
        pl.step(v, 1e-4)
        c = np.clip(v, p.actuator.V_min, p.actuator.V_max)
        lp = c + (np.asarray(lp) - c) * a
        out = np.clip(np.asarray(out) + np.clip(lp - out, -np.asarray(ds), ds), p.actuator.V_min, p.actuator.V_max)
        np.testing.assert_array_equal(pl.pea_voltages, out)
    # creep with a held drive (amplifier and hysteresis off): the fused ZOH's lag states
    p = P.with_values(noise=False, amplifier=False, hysteresis=False)
    pl = StagePlant(p)
    tau, w = np.asarray(p.creep.creep_tau), np.asarray(p.creep.creep_weight)
    lags = np.zeros((6, tau.size))
    for _ in range(200):
        v = 50 + 40 * rng.standard_normal(6)
        pl.step(v, 1e-4)
        u = np.clip(v, 0, 100) - 50.0
        lags = lags * np.exp(-1e-4 / tau) - np.outer(u, w * np.expm1(-1e-4 / tau))
    states = pl.snapshot()["x"][12:].reshape(6, tau.size)
    np.testing.assert_allclose(states, lags, rtol=1e-9, atol=1e-15)
    assert np.max(np.abs(lags)) > 1e-4
