"""Tracking beyond the paper (docs/tracking.md): preview that pays, per-axis weights, learning
across periods, the AFM raster.

- §1 preview: on a ramp the steady error of the DMPC never grows with the preview L and a
  longer horizon is not worse (with the feedforward off it does grow: the property is the
  feedforward's, not the loop's);
- §2 weights: equal weights are the unweighted cost exactly; weighting x and y lowers the
  XY circle's error on the linear stage;
- §3 learning: on the AFM raster (nonlinear stage, noise) the error falls period over
  period to within the target, the first period is not learned, and a snapshot taken
  mid-learning continues bit for bit in a fresh controller;
- §5 the raster reference itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.controller.catalogue import Experiments, raster_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.learning import q_filter_taps
from stage6dof.controller.references import Reference, ReferenceError
from stage6dof.controller.settings import DMPCSettings, SettingsError
from stage6dof.controller.tracking import leg_weight_matrix
from stage6dof.harness.metrics import score
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant

TS = 1e-4
RAMP_V = 80e-6  # m/s: the raster's x speed at 20 Hz, 2 µm p-p
RAMP_START_S = 0.01


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def linear(params):
    """The stage with every nonlinearity and the noise off (the amplifier low-pass stays)."""
    return params.with_values(hysteresis=False, creep=False, noise=False, quantisation=False, misalignment=False)


def _ramp() -> Reference:
    def f(t: np.ndarray) -> np.ndarray:
        out = np.zeros((t.size, 6))
        out[:, 0] = RAMP_V * np.maximum(t - RAMP_START_S, 0.0)
        return out

    return Reference("x ramp", 0.03, None, (0,), f)


def ramp_error(p, Np: int, L: int, **kw) -> float:
    """Mean x error (true pose − reference, m) over the last 10 ms of a 20 ms ramp."""
    ctrl = DMPC(p, DMPCSettings.from_parameters(p, Np=Np, preview_samples=L, **kw))
    res = simulate(StagePlant(p, seed=0), ctrl, _ramp(), 0.03, TS, lead_samples=L, seed=0)
    return float(np.mean(res.pose_true[-100:, 0] - res.reference[-100:, 0]))


# ------------------------------------------------------------------ §1 preview
def test_ramp_error_never_grows_with_preview(linear):
    previews = (0, 2, 5, 10, 20, 40)
    errors = [abs(ramp_error(linear, 40, L)) for L in previews]
    for a, b in zip(errors, errors[1:], strict=False):
        assert b <= a + 1e-12, errors  # 1 pm: the loop's rounding
    assert errors[-1] < 0.01 * errors[0], errors  # the preview removes the ramp lag
    # the same loop without the feedforward: preview acts as a lead and overshoots
    lead = [ramp_error(linear, 40, L, reference_feedforward=False) for L in (0, 10, 40)]
    assert lead[0] < 0 < lead[2] and abs(lead[2]) > 100 * errors[-1], lead


def test_longer_horizon_is_not_worse(linear):
    short = abs(ramp_error(linear, 40, 40))
    long = abs(ramp_error(linear, 80, 80))
    assert long <= short + 1e-12
    assert long < 1e-11  # 10 pm on a 1.6 µm ramp


# ------------------------------------------------------------------ §2 weights
def test_equal_weights_are_the_unweighted_cost(params):
    sT = DMPC(params).legs.matrix
    assert np.array_equal(leg_weight_matrix(sT, (1.0,) * 6), np.eye(6))
    Q = leg_weight_matrix(sT, (4.0, 4.0, 0.25, 1.0, 1.0, 1.0))
    assert np.array_equal(Q, Q.T) and np.linalg.eigvalsh(Q).min() > 0.2
    assert not np.allclose(Q, np.eye(6))
    d = DMPC(params, DMPCSettings.from_parameters(params, tracking_weights=(2.0,) * 6))
    np.testing.assert_array_equal(d.tracking.QPhi, 2.0 * d.Phi)


def _circle_xy_error(p, weights) -> float:
    ctrl = DMPC(p, DMPCSettings.from_parameters(p, preview_samples=10, tracking_weights=weights))
    f0, rad = 20.0, 1.0e-6

    def f(t: np.ndarray) -> np.ndarray:
        out = np.zeros((t.size, 6))
        out[:, 0], out[:, 1] = rad * np.sin(2 * np.pi * f0 * t), rad * (1 - np.cos(2 * np.pi * f0 * t))
        out[:, 2] = 20e-6 * np.sin(2 * np.pi * f0 * t)  # θz moves too, so the weights trade
        return out

    ref = Reference("fast XY circle", 0.1, 0.05, (0, 1, 2), f)
    res = simulate(StagePlant(p, seed=0), ctrl, ref, 0.1, TS, lead_samples=10, seed=0)
    w = res.t >= 0.05
    return float(np.abs(res.pose_true[w, :2] - res.reference[w, :2]).max())


def test_weighting_xy_lowers_the_xy_error(linear):
    plain = _circle_xy_error(linear, (1.0,) * 6)
    xy = _circle_xy_error(linear, (10.0, 10.0, 0.1, 1.0, 1.0, 1.0))
    assert xy < 0.9 * plain, (xy, plain)


# ------------------------------------------------------------------ §3 learning
def test_q_filter_is_zero_phase_and_normalised():
    for m in (0, 3, 10):
        q = q_filter_taps(m)
        assert q.size == 2 * m + 1 and abs(q.sum() - 1.0) < 1e-15
        np.testing.assert_array_equal(q, q[::-1])  # symmetric: zero phase
        assert np.all(q > 0)  # hence |Q(e^{jω})| <= 1


def _raster_run(p, learning: bool, f_hz: float | None = None, pp: float | None = None, coupling="gauss-seidel"):
    ref = raster_reference(p, f_hz, pp)
    n = round(ref.period_s / TS)
    st = DMPCSettings.from_parameters(p, preview_samples=10, learning_period=n if learning else 0)
    res = simulate(StagePlant(p, seed=0), DMPC(p, st), ref, ref.duration_s, TS, coupling, lead_samples=10, seed=0)
    return ref, res


def _per_period_x(ref, res) -> list[float]:
    n = round(ref.period_s / TS)
    e = np.abs(res.pose_measured[:, 0] - res.reference[:, 0])
    return [float(e[j * n : (j + 1) * n].max()) for j in range(res.t.size // n)]


def test_learning_on_the_raster_converges_within_the_target(params):
    skip = Experiments.of(params).raster_skip_periods
    ref, on = _raster_run(params, True)
    _, off = _raster_run(params, False)
    per = _per_period_x(ref, on)
    assert per[2] < per[1] and per[3] < per[2], per  # falls period over period
    s_on = score(ref, on.arrays(), window_start=skip * ref.period_s)["axes"]
    s_off = score(ref, off.arrays(), window_start=skip * ref.period_s)["axes"]
    assert s_on["x"]["max_error_pct"] <= 1.0 and s_on["y"]["max_error_pct"] <= 1.0, s_on
    assert s_on["x"]["max_error_pct"] < 0.5 * s_off["x"]["max_error_pct"]
    # the noise floor: the true-pose error falls with the measured one
    assert s_on["x"]["max_error_true_pct"] < s_off["x"]["max_error_true_pct"]
    # the first period is not learned: until the second period starts the runs agree
    n = round(ref.period_s / TS)
    np.testing.assert_array_equal(on.volts[: n - 20], off.volts[: n - 20])


def test_state_saved_mid_learning_continues_bit_for_bit(params):
    ref = raster_reference(params)
    st = DMPCSettings.from_parameters(params, preview_samples=10, learning_period=500)
    plant, ctrl = StagePlant(params, seed=3), DMPC(params, st)
    k = np.arange(4000)
    refs = ref.sample((k + 10) * TS)
    for i in range(2750):
        ctrl.step(refs[i], plant.pose_measured)
        plant.step(ctrl.u_prev, TS)
    snap, q_after = ctrl.snapshot(), []
    assert np.abs(snap["learning_c"]).max() > 1e-9 and snap["learning_seen"] == 500
    meas = []
    for i in range(2750, 3400):
        meas.append(plant.pose_measured.copy())
        q_after.append(ctrl.step(refs[i], meas[-1]))
    fresh = DMPC(params, st)
    fresh.restore(snap)
    again = [fresh.step(refs[2750 + j], m) for j, m in enumerate(meas)]
    assert np.array(again).tobytes() == np.array(q_after).tobytes()
    bad = {**snap, "learning_phase": 500}
    with pytest.raises(ValueError, match="learning_phase"):
        fresh.check_snapshot(bad)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"learning_period": 15, "preview_samples": 10}, "'learning_period' = 15 must be 0 (off) or exceed"),
        ({"learning_gain": 2.0}, "'learning_gain' must lie in (0, 2), got 2.0"),
        ({"learning_q_halfwidth": 65}, "'learning_q_halfwidth' must lie in 0 … 64, got 65"),
        ({"tracking_weights": (1, 1, -1, 1, 1, 1)}, "'tracking_weights' must be >= 0"),
    ],
)
def test_bad_tracking_settings_are_refused_naming_the_value(params, overrides, needle):
    with pytest.raises(SettingsError) as e:
        DMPCSettings.from_parameters(params, **overrides)
    assert needle in str(e.value)


# ------------------------------------------------------------------ §5 the raster
def test_raster_reference(params):
    x = Experiments.of(params)
    ref = raster_reference(params)
    t = np.arange(round(ref.duration_s / TS)) * TS
    r = ref.sample(t)
    assert np.array_equal(r[0], np.zeros(6))  # starts at home
    assert np.isclose(np.ptp(r[:, 0]), x.raster_pp)
    assert np.isclose(r[-1, 1], x.raster_line_step * 2 * x.raster_periods, rtol=1e-9)
    assert np.all(np.diff(r[:, 1]) >= -1e-18) and np.all(r[:, 2:] == 0)  # rounding of the smoothstep sums
    n = round(ref.period_s / TS)
    steps = np.diff(r[:, 1]) > 1e-15  # y moves only around the x turnarounds
    turn = np.abs(np.abs(r[1:, 0]) - x.raster_pp / 2) < x.raster_pp / 2 * 4 * x.raster_step_s / ref.period_s
    assert np.all(turn[steps]) and n == 500
    with pytest.raises(ReferenceError, match="frequency"):
        raster_reference(params, freq_hz=-1.0)
