"""Metrics (docs/model.md §6, docs/interfaces.md §6) on synthetic runs whose scores are known in closed form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.references import Reference
from stage6dof.harness.metrics import score
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.parameters import load_parameters

H = 1e-4
X, Y, ALPHA, TX, TY, Z = range(6)


@pytest.fixture(scope="module")
def params():
    return load_parameters()


def _sine_ref(amp: float = 2e-6) -> Reference:
    def f(t):
        out = np.zeros((t.size, 6))
        out[:, X] = amp * np.sin(2 * np.pi * t)
        return out

    return Reference("sine", 2.0, 1.0, (X,), f)


def _run(ref: Reference, dt: float = 1e-3):
    t = np.arange(round(ref.duration_s / dt)) * dt
    r = ref.sample(t)
    return t, r


def test_max_and_rms_closed_form():
    amp, c, ct = 2e-6, 0.1e-6, 0.05e-6
    ref = _sine_ref(amp)
    t, r = _run(ref)
    err = c * np.sin(2 * np.pi * 5 * t)  # peaks on the 1 ms grid, whole periods in [1, 2)
    meas, true = r.copy(), r.copy()
    meas[:, X] += err
    true[:, X] -= ct * np.sin(2 * np.pi * 5 * t)
    meas[:, Y] = 3e-9  # a still axis with an error
    out = score(ref, {"t": t, "reference": r, "pose_measured": meas, "pose_true": true})
    ax = out["axes"]["x"]
    assert out["window_start_s"] == 1.0 and out["reason"] is None
    assert ax["max_error"] == pytest.approx(c, rel=1e-12)
    assert ax["rms_error"] == pytest.approx(c / math.sqrt(2), rel=1e-9)
    assert ax["max_error_true"] == pytest.approx(ct, rel=1e-12)
    assert ax["rms_error_true"] == pytest.approx(ct / math.sqrt(2), rel=1e-9)
    assert ax["range"] == pytest.approx(2 * amp, rel=1e-9)
    assert ax["max_error_pct"] == pytest.approx(100 * c / (2 * amp), rel=1e-9)
    assert ax["max_error_true_pct"] == pytest.approx(100 * ct / (2 * amp), rel=1e-9)
    still = out["axes"]["y"]
    assert still["max_error"] == pytest.approx(3e-9) and still["range"] == 0.0
    assert still["max_error_pct"] is None and still["max_error_true_pct"] is None
    assert set(out["axes"]) == set(POSE_AXES)


def test_window_excludes_first_period():
    ref = _sine_ref()
    t, r = _run(ref)
    meas = r.copy()
    meas[t < 1.0, X] += 1e-6  # a transient inside the first period only
    arrays = {"t": t, "reference": r, "pose_measured": meas, "pose_true": r}
    assert score(ref, arrays)["axes"]["x"]["max_error"] == 0.0
    assert score(ref, arrays, window_start=0.5)["axes"]["x"]["max_error"] == pytest.approx(1e-6)


def test_empty_window_gives_none_not_nan():
    ref = _sine_ref()
    t = np.arange(500) * 1e-3  # half a period: nothing after the first period
    r = ref.sample(t)
    out = score(ref, {"t": t, "reference": r, "pose_measured": r, "pose_true": r})
    assert isinstance(out["reason"], str) and "window" in out["reason"]
    for entry in out["axes"].values():
        for key in ("max_error", "rms_error", "max_error_pct", "max_error_true", "max_error_true_pct"):
            assert entry[key] is None
    json.dumps(out, allow_nan=False)  # raises on NaN


def test_settling_first_order(params):
    ref = scenario_reference(1, params)
    tau = 5e-3
    t = np.arange(round(ref.duration_s / H)) * H
    r = ref.sample(t)
    true = np.zeros_like(r)
    for s in ref.steps:
        inside = (t >= s.time_s) & (t < s.end_s)
        true[inside, s.axis] = s.size * (1 - np.exp(-(t[inside] - s.time_s) / tau))
    out = score(ref, {"t": t, "reference": r, "pose_measured": true, "pose_true": true})
    expected = -tau * math.log(params.value("e1_settle_band"))
    assert set(out["settling_time_s"]) == {"x", "y", "z"}
    for value in out["settling_time_s"].values():
        assert abs(value - expected) <= H
    # never settles: None with a reason
    slow = true.copy()
    slow[:, Z] = 0.5 * r[:, Z]
    out = score(ref, {"t": t, "reference": r, "pose_measured": slow, "pose_true": slow})
    assert out["settling_time_s"]["z"] is None and "z" in out["settling_reason"]
    json.dumps(out, allow_nan=False)


def test_staircase_detection(params):
    ref = scenario_reference(3, params)
    t = np.arange(round(ref.duration_s / H)) * H
    r = ref.sample(t)
    rng = np.random.default_rng(1)
    meas = r + 1e-3 * np.array(params.value("e3_steps")) * rng.standard_normal(r.shape)  # steps ≫ noise
    sig = 10 * params.value("e3_steps")[Z]
    meas[:, Z] = sig * rng.standard_normal(t.size)  # z never moves, only noise: nothing detected
    out = score(ref, {"t": t, "reference": r, "pose_measured": meas, "pose_true": r})
    d = out["steps_distinguishable"]
    n = params.value("e3_count")
    for axis in ("x", "y", "alpha", "theta_x", "theta_y"):
        assert d[axis]["distinguishable"] == n and d[axis]["total"] == n
    assert d["z"]["distinguishable"] == 0 and d["z"]["total"] == n
    # a staircase that stops after two steps on y: the last three are not distinguishable
    flat = meas.copy()
    y_stairs = [s for s in ref.staircase if s.axis == Y]
    hold_from = y_stairs[2].t_end
    sel = (t >= hold_from) & (t < y_stairs[-1].t_end)
    flat[sel, Y] = 2 * params.value("e3_steps")[Y] + 1e-3 * params.value("e3_steps")[Y] * rng.standard_normal(sel.sum())
    d = score(ref, {"t": t, "reference": r, "pose_measured": flat, "pose_true": r})["steps_distinguishable"]
    assert d["y"]["distinguishable"] == 2 and d["y"]["steps"] == [True, True, False, False, False]


def test_e6_scored_per_segment(params):
    ref = scenario_reference(6, params)
    t = np.arange(round(ref.duration_s / 1e-3)) * 1e-3
    r = ref.sample(t)
    meas = r.copy()
    seg = ref.segments[Y]
    meas[(t >= seg.t_start + 1.0) & (t < seg.t_end), Y] += 1e-8  # y's scored window
    meas[(t >= ref.segments[X].t_start + 1.0) & (t < ref.segments[X].t_end), Y] += 5e-8  # not y's
    out = score(ref, {"t": t, "reference": r, "pose_measured": meas, "pose_true": r})
    assert out["axes"]["y"]["max_error"] == pytest.approx(1e-8)
    assert out["axes"]["y"]["range"] == pytest.approx(params.value("sine_pp_trans"), rel=1e-6)


def test_e2_strokes(params):
    ref = scenario_reference(2, params)
    t = np.arange(round(ref.duration_s / 1e-3)) * 1e-3
    r = ref.sample(t)
    true = 0.9 * r
    out = score(ref, {"t": t, "reference": r, "pose_measured": true, "pose_true": true})
    for j, axis in enumerate(POSE_AXES):
        s = out["strokes"][axis]
        assert s["expected"] == pytest.approx(ref.strokes[j])
        assert s["reached"] == pytest.approx(0.9 * ref.strokes[j], rel=1e-9)
        assert s["ratio"] == pytest.approx(0.9, rel=1e-9)
