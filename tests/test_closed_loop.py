"""The direct loop's timing (docs/interfaces.md §1) and lead (§2), with fake plant and controller."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import open_loop, simulate
from stage6dof.controller.references import Reference
from stage6dof.plant_model.parameters import load_parameters

H = 1e-4
BIAS = 50.0


class FakePlant:
    """pose ← pose + GAIN·(u − bias) per step; measured = pose + 1 nm; legs = 2·pose."""

    GAIN = 1e-9

    def __init__(self, step_s: float = H) -> None:
        self.step_s = step_s
        self.applied: list[np.ndarray] = []
        self.seeds: list[int | None] = []
        self.reset(None)

    def reset(self, seed=None) -> None:
        self.seeds.append(seed)
        self.pose_true = np.zeros(6)
        self.applied = []
        self._update()

    def _update(self) -> None:
        self.pose_measured = self.pose_true + 1e-9
        self.leg_elongations = 2 * self.pose_true

    def step(self, volts, step_s):
        assert step_s == self.step_s
        self.applied.append(np.array(volts, dtype=float))
        self.pose_true = self.pose_true + self.GAIN * (np.asarray(volts) - BIAS)
        self._update()
        return self.pose_true, self.pose_measured


class FakeController:
    """u(k) = bias + k + 1 + 1e6·r (distinct per step); records what it was given."""

    initial_output = np.full(6, BIAS)

    def __init__(self, with_status: bool = False) -> None:
        self.k = 0
        self.seen_r: list[np.ndarray] = []
        self.seen_y: list[np.ndarray] = []
        self.outputs: list[np.ndarray] = []
        self.resets = 0
        if with_status:
            self.status = SimpleNamespace(solver_status=0, qp_iterations=0, bound_active=False)

    def reset(self) -> None:
        self.resets += 1
        self.k = 0
        self.seen_r, self.seen_y, self.outputs = [], [], []

    def step(self, reference_pose, measured_pose):
        self.seen_r.append(np.array(reference_pose))
        self.seen_y.append(np.array(measured_pose))
        u = BIAS + (self.k + 1) + 1e6 * np.asarray(reference_pose) + np.arange(6) * 0.1
        self.outputs.append(u.copy())
        if hasattr(self, "status"):
            k = self.k
            self.status = SimpleNamespace(solver_status=k % 4, qp_iterations=2 * k, bound_active=k % 2 == 1)
        self.k += 1
        return u


def _ramp() -> Reference:
    def f(t):
        out = np.zeros((t.size, 6))
        out[:, 0] = 1e-6 * t / 1e-2  # 1 µm per 10 ms on x
        return out

    return Reference("ramp", 1e-2, None, (0,), f)


def test_gauss_seidel_applies_u_k():
    plant, ctrl = FakePlant(), FakeController()
    res = simulate(plant, ctrl, _ramp(), 20 * H, H, seed=7)
    assert res.t.shape == (20,) and plant.seeds[-1] == 7 and ctrl.resets == 1
    np.testing.assert_array_equal(res.t, np.arange(20) * H)
    outs = np.array(ctrl.outputs)
    np.testing.assert_array_equal(res.volts, outs)
    np.testing.assert_array_equal(np.array(plant.applied), outs)
    # the controller read the pose at t_k: the recorded pose of row k, and the first is home
    np.testing.assert_array_equal(np.array(ctrl.seen_y), res.pose_measured)
    np.testing.assert_array_equal(res.pose_true[0], np.zeros(6))
    # u(k) moves the pose first at k+1
    np.testing.assert_allclose(res.pose_true[1], FakePlant.GAIN * (outs[0] - BIAS), rtol=1e-12)
    np.testing.assert_allclose(res.legs, 2 * res.pose_true)
    assert res.solver_status is None


def test_jacobi_applies_u_k_minus_1():
    plant, ctrl = FakePlant(), FakeController()
    res = simulate(plant, ctrl, _ramp(), 20 * H, H, coupling="jacobi")
    outs = np.array(ctrl.outputs)
    np.testing.assert_array_equal(res.volts[0], FakeController.initial_output)
    np.testing.assert_array_equal(res.volts[1:], outs[:-1])
    np.testing.assert_array_equal(np.array(plant.applied), res.volts)
    assert res.pose_true[1].tolist() == [0.0] * 6  # u(−1) is the bias: no motion in step 0
    np.testing.assert_allclose(res.pose_true[2], FakePlant.GAIN * (outs[0] - BIAS), rtol=1e-12)
    assert plant.seeds == [None]  # seed None: the plant is not reset


def test_lead_feeds_future_reference_records_present():
    ref = _ramp()
    for L in (0, 3):
        ctrl = FakeController()
        res = simulate(FakePlant(), ctrl, ref, 50 * H, H, lead_samples=L)
        k = np.arange(50)
        np.testing.assert_array_equal(np.array(ctrl.seen_r), ref.sample((k + L) * H))
        np.testing.assert_array_equal(res.reference, ref.sample(k * H))
        assert res.lead_samples == L


def test_status_and_record_every():
    ctrl = FakeController(with_status=True)
    res = simulate(FakePlant(), ctrl, _ramp(), 10 * H, H, record_every=3)
    assert res.t.shape == (4,)
    np.testing.assert_array_equal(res.t, np.array([0, 3, 6, 9]) * H)
    np.testing.assert_array_equal(res.volts, np.array(ctrl.outputs)[::3])
    np.testing.assert_array_equal(res.solver_status, [0, 3, 2, 1])
    np.testing.assert_array_equal(res.qp_iterations, [0, 6, 12, 18])
    np.testing.assert_array_equal(res.bound_active, [False, True, False, True])
    assert set(res.arrays()) >= {"t", "reference", "pose_true", "pose_measured", "volts", "legs", "solver_status"}


def test_steps_from_integer_k_no_drift():
    res = simulate(FakePlant(), FakeController(), _ramp(), 1.0, H)
    assert res.t.size == 10000
    assert res.t[-1] == 9999 * H


def test_bad_arguments():
    with pytest.raises(ValueError):
        simulate(FakePlant(), FakeController(), _ramp(), 10 * H, H, coupling="parallel")
    with pytest.raises(ValueError):
        simulate(FakePlant(), FakeController(), _ramp(), 10 * H, H, lead_samples=-1)
    with pytest.raises(ValueError):
        simulate(FakePlant(), FakeController(), _ramp(), 0.0, H)


def test_open_loop_e2_schedule():
    params = load_parameters()
    ref = scenario_reference(2, params)
    plant = FakePlant(1e-3)
    n = round(ref.duration_s / 1e-3)
    res = open_loop(plant, ref, ref.duration_s, 1e-3)
    assert res.t.size == n
    np.testing.assert_array_equal(np.array(plant.applied), ref.sample_volts(np.arange(n) * 1e-3))
    np.testing.assert_array_equal(res.reference, ref.sample(res.t))
    assert res.volts.min() >= params.actuator.V_min and res.volts.max() <= params.actuator.V_max
    arr = np.tile(np.full(6, BIAS + 1.0), (5, 1))
    res2 = open_loop(FakePlant(), arr, 5 * H, H)
    np.testing.assert_allclose(res2.pose_true[-1], 4 * FakePlant.GAIN)
    assert np.isnan(res2.reference).all()
