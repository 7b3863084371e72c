"""Leg-space PI baseline and its margins tuning (docs/model.md §5, "PID baseline")."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.controller.margins import gains_from_hz, leg_dc_gains, margins_for
from stage6dof.controller.pid import PID
from stage6dof.controller.settings import PIDSettings, SettingsError
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.kinematics import leg_matrix
from stage6dof.plant_model.parameters import load_parameters

TS = 1e-4


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def tuned(params):
    return PID(params)


def test_dc_gains_match_spec(params):
    g = leg_dc_gains(params) * 1e6
    np.testing.assert_allclose(g, [0.1025, 0.0789, 0.0789, 0.132, 0.132, 0.132], rtol=5e-3)


def test_margins_tuning_near_spec_and_at_the_limit(params, tuned):
    m = tuned.margins
    assert all(gm >= 6.0 for gm in m.gain_margin_db)
    assert all(pm >= 45.0 for pm in m.phase_margin_deg)
    f = tuned.bandwidth_hz
    assert np.allclose(f[:3], f[0]) and np.allclose(f[3:], f[3])
    assert abs(f[0] / 176.0 - 1) < 0.15 and abs(f[3] / 32.0 - 1) < 0.15
    # the search found the limit: 1.2× either group's gains violates a margin
    for scale in (np.array([1.2] * 3 + [1.0] * 3), np.array([1.0] * 3 + [1.2] * 3)):
        worse = margins_for(params, TS, tuned.k_i * scale)
        assert not worse.satisfies(6.0, 45.0)


def test_paper_tuning_is_25_hz(params):
    pid = PID(params, PIDSettings.from_parameters(params, tuning="paper"))
    np.testing.assert_allclose(pid.bandwidth_hz, 25.0)
    np.testing.assert_allclose(pid.k_i, gains_from_hz(leg_dc_gains(params), 25.0, 25.0))
    assert pid.margins.satisfies(6.0, 45.0)


def test_settings_validation(params):
    with pytest.raises(SettingsError, match="tuning"):
        PIDSettings.from_parameters(params, tuning="fast")
    with pytest.raises(SettingsError, match="unrecognized"):
        PIDSettings.from_parameters(params, gain=3)
    with pytest.raises(ValueError, match="k_i"):
        PIDSettings.from_parameters(params, k_i=(1.0, 2.0))


def test_pi_law_clip_and_tracking(params, tuned):
    st = PIDSettings.from_parameters(params, k_i=tuple(tuned.k_i))
    pid = PID(params, st)
    assert np.array_equal(pid.initial_output, np.full(6, 50.0))
    r = np.array([1e-6, 0, 0, 0, 0, 0])
    u1 = pid.step(r, np.zeros(6))
    np.testing.assert_allclose(u1, 50.0 + tuned.k_i * TS * (leg_matrix(params) @ r))
    snap = pid.snapshot()
    u2 = pid.step(r, np.zeros(6))
    pid.restore(snap)
    assert np.array_equal(pid.step(r, np.zeros(6)), u2)
    # far outside the stroke: clipped to 0 … 100 V
    for _ in range(2000):
        u = pid.step(np.array([1.0, 0, 0, 0, 0, 0]), np.zeros(6))
    assert np.all(u >= 0.0) and np.all(u <= 100.0) and {u[1], u[2]} == {0.0, 100.0}
    with pytest.raises(ValueError, match="measured_pose"):
        pid.step(r, [np.nan] * 6)
    # constant reference on the linear plant (no amplifier): zero steady-state error
    pid = PID(params, PIDSettings.from_parameters(params, tuning="paper"))
    d = StageDynamics(params).discrete(TS)
    x = np.zeros(12)
    r = np.array([1e-6, -1e-6, 10e-6, 5e-6, -5e-6, 2e-6])
    for _ in range(4000):
        u = pid.step(r, x[:6])
        x = d.Ad @ x + d.Bd @ (u - 50.0)
    assert np.max(np.abs(leg_matrix(params) @ (r - x[:6]))) < 1e-10
