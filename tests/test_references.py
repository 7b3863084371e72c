"""Scenario references E1 … E10 (docs/model.md §6), strokes (§3), CSV references, lead (docs/interfaces.md §2)."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.reference_csv import load_reference_csv
from stage6dof.controller.references import LeadingReference, ReferenceError, static_leg_voltages, stroke_voltages
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import load_parameters

X, Y, ALPHA, TX, TY, Z = range(6)


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def half_strokes(params):
    return StageDynamics(params).strokes() / 2


def test_e5_circle(params):
    ref = scenario_reference("e5", params)
    R, f = params.value("circle_radius"), params.value("circle_freq_hz")
    t = np.linspace(0, ref.duration_s, 4001)
    q = ref.sample(t)
    np.testing.assert_allclose(np.hypot(q[:, X], q[:, Y]), R, rtol=1e-12)
    np.testing.assert_allclose(q[0], [R, 0, 0, 0, 0, 0], atol=1e-18)
    one = t[t < 1 / f]  # one period, evenly sampled: centre at home
    assert abs(ref.sample(one)[:, :2].mean(axis=0)).max() < 1e-3 * R
    np.testing.assert_allclose(ref.sample(t + 1 / f), q, atol=1e-15)
    np.testing.assert_allclose(ref(0.25 / f), [0, R, 0, 0, 0, 0], atol=1e-15)
    assert ref.period_s == pytest.approx(1 / f) and set(ref.moving_axes) == {X, Y}
    for alias in (5, "5", "E5", "circle-xy", "xy_circle"):
        assert scenario_reference(alias, params).name == ref.name


def test_unknown_scenario(params):
    for bad in (0, 11, "e11", "square", True):
        with pytest.raises(ReferenceError):
            scenario_reference(bad, params)


def test_e8_matches_eq21_minus_centre(params):
    ref = scenario_reference("e8", params)
    for t in (0.0, 0.13, 0.5, 1.0, 1.77, 3.21):
        x = 3 + 2 * np.sin(np.pi * t - np.pi / 2) + np.sin(8 * np.pi * t - np.pi / 2)
        y = 3 + 2 * np.sin(np.pi * t) + np.sin(8 * np.pi * t)
        np.testing.assert_allclose(ref(t)[:2], [(x - 3) * 1e-6, (y - 3) * 1e-6], atol=1e-15)
        assert not ref(t)[2:].any()
    assert ref.period_s == pytest.approx(2.0)


def test_e9_pentagon(params):
    ref = scenario_reference("pentagon", params)
    R, lap = 3.15e-6, 5.0
    assert ref.period_s == pytest.approx(lap)
    vertices = ref.sample(np.arange(5) * lap / 5)
    np.testing.assert_allclose(np.hypot(vertices[:, X], vertices[:, Z]), R, rtol=1e-12)
    np.testing.assert_allclose(vertices[0, [X, Z]], [R, 0], atol=1e-18)
    # edge midpoints at R cos 36°, and equal side lengths (regular)
    mids = ref.sample((np.arange(5) + 0.5) * lap / 5)
    np.testing.assert_allclose(np.hypot(mids[:, X], mids[:, Z]), R * np.cos(np.pi / 5), rtol=1e-12)
    # constant speed along the edges, one lap per 5 s
    t = np.arange(0, lap, 1e-3)
    q = ref.sample(t)
    speed = np.hypot(np.diff(q[:, X]), np.diff(q[:, Z])) / 1e-3
    side = 2 * R * np.sin(np.pi / 5)
    inside = np.abs(speed - speed.max()) < 1e-9 * speed.max()
    assert inside.mean() > 0.99
    assert speed.max() == pytest.approx(5 * side / lap, rel=1e-9)
    np.testing.assert_allclose(ref.sample(t + lap), q, atol=1e-15)
    assert not q[:, [Y, ALPHA, TX, TY]].any()


def test_e10_helix(params):
    ref = scenario_reference("helix", params)
    t = np.linspace(0, 7.5, 751)
    q = ref.sample(t)
    np.testing.assert_allclose(np.diff(q[:, Z]) / np.diff(t), 0.8e-6, rtol=1e-9)
    assert q[0, Z] == 0 and q[-1, Z] == pytest.approx(6e-6)
    np.testing.assert_allclose(q[:, X], 3e-6 * np.sin(2 * np.pi * t), atol=1e-18)
    np.testing.assert_allclose(q[:, Y], -3e-6 * np.cos(2 * np.pi * t), atol=1e-18)
    assert ref.duration_s == pytest.approx(7.5)


def test_e4_and_e7(params):
    e4 = scenario_reference(4, params)
    assert e4(0.0)[Y] == 0.0 and e4(0.25)[Y] == pytest.approx(2.5e-6)
    assert e4.moving_axes == (Y,)
    e7 = scenario_reference("circle-yz", params)
    np.testing.assert_allclose(e7(0.0), [0, 2.5e-6, 0, 0, 0, 0], atol=1e-18)
    np.testing.assert_allclose(e7(0.25), [0, 0, 0, 0, 0, 2.5e-6], atol=1e-15)


def test_e1_steps_and_return(params):
    ref = scenario_reference(1, params)
    assert [s.axis for s in ref.steps] == [X, Y, Z] and ref.period_s is None
    seg, ts = params.value("e1_axis_s"), params.value("e1_step_time_s")
    for i, s in enumerate(ref.steps):
        assert s.time_s == pytest.approx(i * seg + ts) and s.end_s == pytest.approx((i + 1) * seg)
        assert ref(s.time_s - 1e-6)[s.axis] == 0 and ref(s.time_s + 1e-6)[s.axis] == params.value("e1_step")
        assert ref(s.end_s + 1e-6)[s.axis] == 0  # back to home before the next axis' step
        assert np.count_nonzero(ref(s.time_s + 1e-3)) == 1


def test_e3_staircase(params):
    ref = scenario_reference("staircase", params)
    n, h = params.value("e3_count"), params.value("e3_hold_s")
    assert len(ref.staircase) == 6 * (n + 1)
    for s in ref.staircase:
        mid = 0.5 * (s.t_start + s.t_end)
        assert s.t_end - s.t_start == pytest.approx(h)
        assert ref(mid)[s.axis] == pytest.approx(s.index * params.value("e3_steps")[s.axis])
        assert np.count_nonzero(ref(mid)) == (1 if s.index else 0)


def test_e6_segments(params):
    ref = scenario_reference(6, params)
    L = params.value("e6_axis_s")
    amps = np.array([5e-6, 5e-6, 180e-6, 80e-6, 80e-6, 5e-6]) / 2
    for a in range(6):
        q = ref(a * L + 0.25 / params.value("sine_freq_hz"))
        assert q[a] == pytest.approx(amps[a]) and np.count_nonzero(q) == 1
        assert ref(a * L)[a] == 0.0


def test_every_scenario_within_strokes(params, half_strokes):
    for k in range(1, 11):
        ref = scenario_reference(k, params)
        q = ref.sample(np.arange(0, ref.duration_s, 5e-4))
        assert (np.abs(q) <= half_strokes * (1 + 1e-9)).all(), ref.name
        v = static_leg_voltages(params, q)
        assert v.min() >= params.actuator.V_min - 1e-6 and v.max() <= params.actuator.V_max + 1e-6, ref.name


def test_stroke_voltages(params, half_strokes):
    G = StageDynamics(params).static_gain
    for sign in (+1, -1):
        volts = stroke_voltages(params, sign)
        for j, axis in enumerate(POSE_AXES):
            dv = volts[axis] - params.actuator.V_bias
            assert np.abs(dv).max() == pytest.approx(50.0)
            pose = G @ dv
            assert pose[j] == pytest.approx(sign * half_strokes[j], rel=1e-9)
            assert np.abs(np.delete(pose, j)).max() < 1e-9 * np.abs(pose).max()
    e2 = scenario_reference(2, params)
    np.testing.assert_allclose(e2.sample_volts(np.array([0.0]))[0], stroke_voltages(params)["x"])


def test_leading_reference(params):
    ref = scenario_reference(5, params)
    lead = LeadingReference(ref, 10, 1e-4)
    np.testing.assert_allclose(lead.at_step(3), ref(13e-4), atol=0)
    np.testing.assert_allclose(lead.sample_steps(4), ref.sample(np.arange(10, 14) * 1e-4), atol=0)
    with pytest.raises(ValueError):
        LeadingReference(ref, -1, 1e-4)


# --- CSV ---------------------------------------------------------------------------

HEADER = "time,x,y,alpha,theta_x,theta_y,z"


def _write(tmp_path, text, name="ref.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_csv_interpolates(tmp_path, params):
    p = _write(tmp_path, f"{HEADER}\n0,0,0,0,0,0,0\n0.1,1e-6,0,0,0,0,-2e-6\n0.3,1e-6,2e-6,0,0,0,0\n")
    ref = load_reference_csv(p, params)
    np.testing.assert_allclose(ref(0.05), [0.5e-6, 0, 0, 0, 0, -1e-6], atol=1e-18)
    np.testing.assert_allclose(ref(0.2), [1e-6, 1e-6, 0, 0, 0, -1e-6], atol=1e-18)
    np.testing.assert_allclose(ref(5.0), [1e-6, 2e-6, 0, 0, 0, 0], atol=1e-18)  # hold after last row
    assert ref.duration_s == pytest.approx(0.3) and ref.moving_axes == (X, Y, Z)


def test_csv_column_order_free(tmp_path, params):
    p = _write(tmp_path, "z,time,x,y,alpha,theta_x,theta_y\n1e-6,0,0,0,0,0,0\n2e-6,1,0,0,0,0,0\n")
    assert load_reference_csv(p, params)(0.5)[Z] == pytest.approx(1.5e-6)


@pytest.mark.parametrize(
    ("body", "row", "column", "words"),
    [
        ("0,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n", 3, "time", "backwards"),
        ("0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n", 3, "time", "duplicate"),
        ("0,0,0,0,0,0,0\n0.1,0,nan,0,0,0,0\n", 2, "y", "finite"),
        ("0,0,0,0,0,0,0\n0.1,0,0,0,inf,0,0\n", 2, "theta_x", "finite"),
        ("0,0,0,0,0,0,0\n0.1,0,0,abc,0,0,0\n", 2, "alpha", "number"),
        ("0,0,0,0,0,0,0\n0.1,5e-6,0,0,0,0,0\n", 2, "x", "stroke"),
        ("0,0,0,0,0,0,0\n0.1,0,0,0,0,0,-7e-6\n", 2, "z", "stroke"),
        ("0,0,0,0,0,0,0\n0.1,4e-6,4.5e-6,0,0,0,0\n", 2, None, "leg d"),
    ],
)
def test_bad_csv_names_row_and_column(tmp_path, params, body, row, column, words):
    p = _write(tmp_path, f"{HEADER}\n{body}")
    with pytest.raises(ReferenceError) as exc:
        load_reference_csv(p, params)
    msg = str(exc.value)
    assert str(p) in msg and f"data row {row}" in msg and words in msg
    assert "column '" in msg
    if column is not None:
        assert f"column {column!r}" in msg


def test_csv_missing_unknown_column_and_empty(tmp_path, params):
    cases = [
        ("time,x,y,alpha,theta_x,z\n0,0,0,0,0,0\n", "column 'theta_y'", "missing"),
        (f"{HEADER},w\n0,0,0,0,0,0,0,0\n", "column 'w'", "unknown"),
        ("", "column 'time'", "empty"),
        (f"{HEADER}\n", "column 'time'", "no data rows"),
    ]
    for i, (text, column, words) in enumerate(cases):
        p = _write(tmp_path, text, f"bad{i}.csv")
        with pytest.raises(ReferenceError) as exc:
            load_reference_csv(p, params)
        msg = str(exc.value)
        assert str(p) in msg and column in msg and words in msg, msg
    assert issubclass(ReferenceError, ValueError)
