"""Steady-state Kalman filter with input disturbances (docs/model.md §5 "State")."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.controller.design_model import design_model
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.observer import SteadyStateKalman
from stage6dof.controller.settings import DMPCSettings
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.kinematics import leg_matrix
from stage6dof.plant_model.parameters import load_parameters

TS = 1e-4


@pytest.fixture(scope="module")
def params():
    return load_parameters()


def test_design_model_matches_plant_zoh(params):
    dm = design_model(params, TS, 1e6, amplifier=False)
    d = StageDynamics(params).discrete(TS)
    assert np.allclose(dm.A, d.Ad) and np.allclose(dm.B, d.Bd * 1e6)
    assert np.allclose(dm.C[:, :6], leg_matrix(params))
    # the delay chain: a step on u reaches the plant states one sample later per delay
    dd = design_model(params, TS, 1e6, amplifier=False, delay_samples=2)
    x = np.zeros(dd.n)
    x = dd.A @ x + dd.B @ np.ones(6)
    assert np.allclose(x[:12], 0)
    x = dd.A @ x
    assert np.allclose(x[:12], 0)
    x = dd.A @ x
    assert np.allclose(x[:12], d.Bd.sum(axis=1) * 1e6)


def test_filter_stable_and_estimates_disturbance(params):
    dm = design_model(params, TS, 1e6, amplifier=True)
    kf = SteadyStateKalman(dm, 1e-3, 5e-3, 1e-6)
    assert kf.spectral_radius() < 1.0
    d_true = np.array([2.0, -1.0, 0.5, 3.0, 0.0, -2.0])
    rng = np.random.default_rng(0)
    x = np.zeros(dm.n)
    u_prev = np.zeros(6)
    for _ in range(4000):
        y = dm.C @ x
        kf.update(y, u_prev)
        u = rng.normal(0, 2.0, 6)
        x = dm.A @ x + dm.B @ u + dm.E @ d_true
        u_prev = u
    assert np.allclose(kf.disturbance, d_true, atol=0.05)
    # filtered form: the estimate's output matches y(k) closely
    y = dm.C @ x
    kf.update(y, u_prev)
    assert np.allclose(dm.C @ kf.xi[: dm.n], y, atol=5e-3)


def test_offset_free_with_constant_input_disturbance(params):
    """Constant reference, constant input disturbance on the linear plant: zero steady-state error."""
    st = DMPCSettings.from_parameters(params, amplifier_in_model=False)
    c = DMPC(params, st)
    d = StageDynamics(params).discrete(TS)
    dist = np.array([4.0, -3.0, 2.0, -5.0, 1.0, 3.0])  # V at the plant input
    r = np.array([1e-6, -0.5e-6, 20e-6, 5e-6, -10e-6, 1e-6])
    x = np.zeros(12)
    for _ in range(3000):
        u = c.step(r, x[:6])
        x = d.Ad @ x + d.Bd @ (u - params.actuator.V_bias + dist)
    T = leg_matrix(params)
    assert np.max(np.abs(T @ (r - x[:6]))) < 1e-12
    assert np.allclose(c.state_estimate[-6:], dist, rtol=1e-3, atol=1e-3)
