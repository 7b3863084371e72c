"""DMPC (docs/model.md §5; docs/interfaces.md §1-§3, §5) against the linear plant.

The nonlinear closed-loop tests (E4/E5 with hysteresis, noise) live with the plant.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.pid import PID
from stage6dof.controller.settings import DMPCSettings, PIDSettings, SettingsError
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.kinematics import leg_matrix
from stage6dof.plant_model.parameters import load_parameters

TS = 1e-4


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def plant_zoh(params):
    return StageDynamics(params).discrete(TS)


def circle(k: int, radius: float = 2.5e-6, hz: float = 1.0) -> np.ndarray:
    t = k * TS
    return np.array([radius * np.cos(2 * np.pi * hz * t), radius * np.sin(2 * np.pi * hz * t), 0, 0, 0, 0])


def run_linear(ctrl, plant_zoh, refs, vb=50.0, record=None):
    """Gauss-Seidel loop on the linear plant (docs/interfaces.md §1): q(k) → u(k) over [k, k+1)."""
    x = np.zeros(12)
    qs, us = [], []
    for k, r in enumerate(refs):
        q = x[:6].copy()
        u = ctrl.step(r, q)
        if record is not None:
            record(k, ctrl, u)
        qs.append(q)
        us.append(u)
        x = plant_zoh.Ad @ x + plant_zoh.Bd @ (u - vb)
    return np.array(qs), np.array(us)


def linear_settings(params, **kw):
    return DMPCSettings.from_parameters(params, amplifier_in_model=False, **kw)


# --------------------------------------------------------------------- settings
def test_settings_validation(params):
    with pytest.raises(SettingsError, match="unrecognized"):
        DMPCSettings.from_parameters(params, horizon=3)
    with pytest.raises(ValueError, match="r_w"):
        DMPCSettings.from_parameters(params, r_w=-1.0)
    with pytest.raises(ValueError, match="du_max"):
        DMPCSettings.from_parameters(params, du_max=(1.0, 2.0))
    with pytest.raises(ValueError, match="Nc"):
        DMPCSettings.from_parameters(params, Nc=50)
    st = DMPCSettings.from_parameters(params)
    assert st.Np == 40 and st.Nc == 4 and st.r_w == 1.0 and st.preview_samples == 0
    assert st.du_max == (3.7, 3.7, 3.7, 1.7, 1.7, 1.7)


# --------------------------------------------------------------------- eq (20)
def independent_first_move(dmpc: DMPC, params, xi_prev, xi_now, ref_pose, r_w):
    """Eq (15)-(20) from scratch: augmented model, F, Φ by matrix powers, closed form."""
    A_m, B_m, C_m = dmpc.design.A, dmpc.design.B, dmpc.design.C
    n = A_m.shape[0]
    A = np.block([[A_m, np.zeros((n, 6))], [C_m @ A_m, np.eye(6)]])
    B = np.vstack([B_m, C_m @ B_m])
    C = np.hstack([np.zeros((6, n)), np.eye(6)])
    Np, Nc = dmpc.settings.Np, dmpc.settings.Nc
    F = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(1, Np + 1)])
    Phi = np.zeros((6 * Np, 6 * Nc))
    for i in range(Np):
        for j in range(Nc):
            if i >= j:
                Phi[6 * i : 6 * i + 6, 6 * j : 6 * j + 6] = C @ np.linalg.matrix_power(A, i - j) @ B
    x = np.concatenate([xi_now[:n] - xi_prev[:n], C_m @ xi_now[:n]])
    Rs = np.tile(1e6 * leg_matrix(params) @ ref_pose, Np)
    dU = np.linalg.solve(Phi.T @ Phi + r_w * np.eye(6 * Nc), Phi.T @ (Rs - F @ x))
    return dU


def test_first_move_equals_closed_form(params, plant_zoh):
    c = DMPC(params, linear_settings(params))
    kf_xi = np.zeros(c.observer.n)
    x = np.zeros(12)
    u_prev = np.full(6, params.actuator.V_bias)
    for k in range(300):
        r = circle(k, 0.5e-6, 20.0)
        q = x[:6].copy()
        xi_prev = kf_xi.copy()
        # the observer's reference implementation, step by step
        kf_xi = (
            c.observer.M_xi @ xi_prev
            + c.observer.M_u @ (u_prev - params.actuator.V_bias)
            + c.observer.L @ (1e6 * leg_matrix(params) @ q)
        )
        u = c.step(r, q)
        assert c.status.solver_status == 0
        dU = independent_first_move(c, params, xi_prev, kf_xi, r, 1.0)
        np.testing.assert_allclose(u - u_prev, dU[:6], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(c.last_du, dU, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(c.state_estimate, kf_xi, rtol=1e-9, atol=1e-8)
        u_prev = u
        x = plant_zoh.Ad @ x + plant_zoh.Bd @ (u - params.actuator.V_bias)


def test_fast_path_equals_osqp_when_no_bound_active(params, plant_zoh):
    refs = [circle(k, 1.0e-6, 5.0) for k in range(1500)]
    fast = DMPC(params, linear_settings(params))
    qp = DMPC(params, linear_settings(params, force_qp=True, eps_abs=1e-10, eps_rel=1e-10, polish=True, max_iter=20000))
    _, u_fast = run_linear(fast, plant_zoh, refs)
    statuses = []
    _, u_qp = run_linear(qp, plant_zoh, refs, record=lambda k, c, u: statuses.append(c.status))
    assert all(s.solver_status == 1 and not s.bound_active for s in statuses)
    du_fast, du_qp = np.diff(u_fast, axis=0), np.diff(u_qp, axis=0)
    assert np.max(np.abs(du_fast - du_qp)) <= 1e-6 * np.max(np.abs(du_fast))
    np.testing.assert_allclose(u_qp, u_fast, rtol=1e-6)


# --------------------------------------------------------------------- constraints
@pytest.mark.parametrize("target", [5e-6, 1.0])
def test_bounds_hold_in_saturation(params, plant_zoh, target):
    """A 5 µm X step (legs 2/3 to their limits) and a reference far outside the stroke."""
    st = DMPCSettings.from_parameters(params, amplifier_in_model=False)
    c = DMPC(params, st)
    refs = [np.array([target if k >= 50 else 0.0, 0, 0, 0, 0, 0]) for k in range(1500)]
    log = []
    qs, us = run_linear(c, plant_zoh, refs, record=lambda k, c, u: log.append(c.status))
    assert np.all(np.isfinite(us)) and np.all(np.isfinite(qs))
    assert np.all(us >= 0.0) and np.all(us <= 100.0)
    du = np.diff(np.vstack([np.full(6, 50.0), us]), axis=0)
    assert np.all(np.abs(du) <= np.array(st.du_max) + 1e-9)
    codes = np.array([s.solver_status for s in log])
    assert np.mean(codes[100:] > 0) > 0.9  # OSQP on almost every step once saturated
    assert np.all(codes[100:] != 3)
    assert any(s.bound_active for s in log)
    # legs 2/3 pinned at their limits
    assert {round(us[-1, 1]), round(us[-1, 2])} == {0, 100}


def test_random_inputs_never_nan(params):
    rng = np.random.default_rng(1)
    c = DMPC(params, DMPCSettings.from_parameters(params, preview_samples=5))
    for scale in (1e-7, 1e-5, 1e-3, 1.0, 1e6):
        for _ in range(200):
            u = c.step(rng.normal(0, scale, 6), rng.normal(0, scale, 6))
            assert u.shape == (6,) and np.all(np.isfinite(u))
            assert np.all(u >= 0.0) and np.all(u <= 100.0)


def test_non_finite_input_rejected_without_side_effects(params):
    c = DMPC(params, DMPCSettings.from_parameters(params, preview_samples=3))
    ref = circle(3)
    for k in range(5):
        c.step(circle(k), np.zeros(6))
    before = c.snapshot()
    with pytest.raises(ValueError, match="reference_pose"):
        c.step([np.nan, 0, 0, 0, 0, 0], np.zeros(6))
    with pytest.raises(ValueError, match="measured_pose"):
        c.step(ref, [0, 0, np.inf, 0, 0, 0])
    after = c.snapshot()
    for key in ("xi", "u_prev", "du", "y", "preview_window"):
        assert np.array_equal(before[key], after[key])
    assert before["preview_count"] == after["preview_count"]


# --------------------------------------------------------------------- state
def test_snapshot_restore_bit_identical_through_osqp(params, plant_zoh):
    st = DMPCSettings.from_parameters(params, amplifier_in_model=False, preview_samples=4)
    c = DMPC(params, st)
    refs = [np.array([5e-6 if k >= 20 else 0.0, 1e-6, 0, 0, 0, 0]) for k in range(400)]
    x = np.zeros(12)
    for k in range(60):
        u = c.step(refs[k], x[:6])
        x = plant_zoh.Ad @ x + plant_zoh.Bd @ (u - 50.0)
    snap = pickle.loads(pickle.dumps(c.snapshot()))
    x_snap = x.copy()

    def continue_run(ctrl, x):
        out, codes = [], []
        for k in range(60, 200):
            u = ctrl.step(refs[k], x[:6])
            out.append(u)
            codes.append(ctrl.status.solver_status)
            x = plant_zoh.Ad @ x + plant_zoh.Bd @ (u - 50.0)
        return np.array(out), codes

    first, codes = continue_run(c, x_snap.copy())
    assert sum(code > 0 for code in codes) > 50
    c.restore(snap)
    again, _ = continue_run(c, x_snap.copy())
    fresh = DMPC(params, st)
    fresh.restore(snap)
    third, _ = continue_run(fresh, x_snap.copy())
    assert np.array_equal(first, again)
    assert np.array_equal(first, third)


def test_reset_and_initial_output(params):
    c = DMPC(params)
    assert np.array_equal(c.initial_output, np.full(6, 50.0))
    u0 = c.step(np.zeros(6), np.zeros(6))
    assert np.allclose(u0, 50.0)
    c.step(circle(0), np.zeros(6))
    c.reset()
    assert np.array_equal(c.step(np.zeros(6), np.zeros(6)), u0)


def test_preview_with_lead_tracks_better(params, plant_zoh):
    """Lead-L references (docs/interfaces.md §2): preview lowers the circle error on the linear plant."""
    errs = {}
    for L in (0, 10):
        c = DMPC(params, linear_settings(params, preview_samples=L))
        refs = [circle(k + L, 2.5e-6, 10.0) for k in range(3000)]
        qs, _ = run_linear(c, plant_zoh, refs)
        true_refs = np.array([circle(k, 2.5e-6, 10.0) for k in range(3000)])
        errs[L] = np.max(np.abs(true_refs[1000:, :2] - qs[1000:, :2]))
    assert errs[10] < 0.5 * errs[0]


def test_dmpc_beats_pi_on_circle(params, plant_zoh):
    """E5-like circle (x = 2.5 µm cos 2πt, y = 2.5 µm sin 2πt) on the linear plant."""
    n = 12000
    refs = [circle(k) for k in range(n)]
    true = np.array(refs)
    qd, _ = run_linear(DMPC(params, linear_settings(params)), plant_zoh, refs)
    pid = PID(params, PIDSettings.from_parameters(params, amplifier_in_model=False))
    qp, _ = run_linear(pid, plant_zoh, refs)
    e_dmpc = np.max(np.abs(true[10000:, :2] - qd[10000:, :2]))
    e_pid = np.max(np.abs(true[10000:, :2] - qp[10000:, :2]))
    assert e_dmpc < 0.8 * e_pid
