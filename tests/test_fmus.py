"""The four FMUs on their own and in a loop (docs/interfaces.md §1, §2, §5).

validate_fmu finds nothing; each FMU gives the right numbers under fmpy.simulate_fmu;
FMU state (get/set, serialise, into a fresh instance) and fmi2Reset are exact; bad
input is fmi2Error with a readable log line, never a crash.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.defaults import DMPCDefaults
from stage6dof.harness.errors import FmuCallError
from stage6dof.harness.fmu_instance import FmuInstance
from stage6dof.plant_model.conventions import FMU_NAMES, POSE_AXES
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import load_parameters

NAMES = FMU_NAMES
SWITCHES_OFF = {n: False for n in ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")}


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_finds_no_problem(fmu_dir, name):
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_units_dependencies_state(fmu_dir, name):
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert {u.name for u in md.unitDefinitions} >= {"m"} or name in ("PID", "DMPC")
    for out in md.outputs:
        assert out.dependencies == []  # dependencies="": no direct feedthrough
    for v in md.modelVariables:
        if v.name.startswith("V_"):
            assert v.unit == "V"
        if v.name in ("x", "x_meas", "x_ref", "z_ref"):
            assert v.unit == "m"
        if v.name.startswith("alpha"):
            assert v.unit == "rad"


def test_enumerated_parameters_are_integers_with_named_items(fmu_dir):
    """Integer, not Enumeration: libcosim ignores FMI 2.0 Enumerations, fmpy's SSP cannot pass Strings."""
    traj = read_model_description(str(fmu_dir / "Trajectory.fmu"))
    scen = next(v for v in traj.modelVariables if v.name == "scenario")
    assert scen.type == "Integer" and scen.causality == "parameter"
    assert "0 = csv" in scen.description and "5 = E5_xy_circle" in scen.description
    assert "10 = E10_helix" in scen.description
    pid = read_model_description(str(fmu_dir / "PID.fmu"))
    tuning = next(v for v in pid.modelVariables if v.name == "tuning")
    assert tuning.type == "Integer" and "1 = margins" in tuning.description and "2 = paper" in tuning.description


def test_stage_plant_alone_static_gain(fmu_dir):
    """+10 V on leg 1, realism off: α ≈ 8.98 µrad, y ≈ 0.652 µm (docs/model.md §4), = K⁻¹Tᵀdiag(…)·10 V."""
    dtype = [("time", float)] + [(f"V_{i}", float) for i in range(1, 7)]
    inp = np.array([(0.0, 60, 50, 50, 50, 50, 50), (1.0, 60, 50, 50, 50, 50, 50)], dtype=dtype)
    res = simulate_fmu(
        str(fmu_dir / "StagePlant.fmu"),
        stop_time=0.3,
        output_interval=1e-4,
        input=inp,
        start_values=SWITCHES_OFF,
        output=list(POSE_AXES),
    )
    static = StageDynamics(load_parameters()).static_gain[:, 0] * 10.0
    final = np.array([res[a][-1] for a in POSE_AXES])
    assert final[2] == pytest.approx(8.98e-6, rel=1e-3)
    assert final[1] == pytest.approx(0.652e-6, rel=1e-3)
    np.testing.assert_allclose(final, static, rtol=1e-6, atol=1e-15)


def test_stage_plant_any_step(fmu_dir):
    """1e-3 s communication steps (sub-stepped inside) reach the same static pose."""
    dtype = [("time", float)] + [(f"V_{i}", float) for i in range(1, 7)]
    inp = np.array([(0.0, 50, 50, 50, 62, 50, 50), (1.0, 50, 50, 50, 62, 50, 50)], dtype=dtype)
    res = simulate_fmu(
        str(fmu_dir / "StagePlant.fmu"),
        stop_time=0.3,
        output_interval=1e-3,
        input=inp,
        start_values=SWITCHES_OFF,
        output=list(POSE_AXES),
    )
    static = StageDynamics(load_parameters()).static_gain[:, 3] * 12.0
    np.testing.assert_allclose([res[a][-1] for a in POSE_AXES], static, rtol=1e-5, atol=1e-14)


def test_trajectory_e5_is_the_circle(fmu_dir):
    p = load_parameters()
    res = simulate_fmu(
        str(fmu_dir / "Trajectory.fmu"),
        stop_time=1.0,
        output_interval=1e-4,
        start_values={"scenario": 5},
        output=[f"{a}_ref" for a in POSE_AXES],
    )
    ref = scenario_reference(5, p).sample(res["time"])
    for j, a in enumerate(POSE_AXES):  # one sample off would be 1.6e-9 m
        np.testing.assert_allclose(res[f"{a}_ref"], ref[:, j], rtol=0, atol=1e-12 * p.value("circle_radius"))
    np.testing.assert_allclose(np.hypot(res["x_ref"], res["y_ref"]), p.value("circle_radius"), rtol=1e-12)
    assert res["x_ref"][0] == pytest.approx(p.value("circle_radius"))
    k = int(round(0.25 / 1e-4))
    assert res["y_ref"][k] == pytest.approx(p.value("circle_radius"), rel=1e-9)


# --------------------------------------------------------------------------------------
# a small Gauss-Seidel loop on FmuInstance, for state tests


class Loop:
    """Trajectory → controller → StagePlant on three FmuInstances (GS: controller, plant, trajectory)."""

    def __init__(self, fmu_dir, controller="DMPC", trajectory=None, seed=5):
        self.h = 1e-4
        self.fmus = {}
        for name in ("Trajectory", controller, "StagePlant"):
            md = read_model_description(str(fmu_dir / f"{name}.fmu"))
            self.fmus[name] = (FmuInstance(name, fmu_dir / f"{name}.fmu", md), md)
        self.ctrl = controller
        self.params = {"StagePlant": {"seed": seed}, "Trajectory": dict(trajectory or {})}
        self.vr = {n: {v.name: v.valueReference for v in md.modelVariables} for n, (_i, md) in self.fmus.items()}
        self.init()

    def init(self):
        for name, (inst, _md) in self.fmus.items():
            for k, v in self.params.get(name, {}).items():
                inst.set_value(k, v)
            inst.setup(0.0, None)
            inst.enter_initialization()
        for inst, _md in self.fmus.values():
            inst.exit_initialization()
        self.k = 0

    def get(self, name, names):
        inst = self.fmus[name][0]
        return inst.get_values("Real", [self.vr[name][n] for n in names])

    def set(self, name, names, values):
        self.fmus[name][0].set_values("Real", [self.vr[name][n] for n in names], values)

    def step(self):
        c, t = self.ctrl, self.k * self.h
        self.set(c, [f"{a}_ref" for a in POSE_AXES], self.get("Trajectory", [f"{a}_ref" for a in POSE_AXES]))
        self.set(c, [f"{a}_meas" for a in POSE_AXES], self.get("StagePlant", [f"{a}_meas" for a in POSE_AXES]))
        self.fmus[c][0].do_step(t, self.h)
        volts = self.get(c, [f"V_{i}" for i in range(1, 7)])
        self.set("StagePlant", [f"V_{i}" for i in range(1, 7)], volts)
        self.fmus["StagePlant"][0].do_step(t, self.h)
        self.fmus["Trajectory"][0].do_step(t, self.h)
        self.k += 1
        status = self.fmus[c][0].get_values("Integer", [self.vr[c]["solver_status"]])[0] if c == "DMPC" else 0
        return self.get("StagePlant", [*POSE_AXES, *(f"{a}_meas" for a in POSE_AXES)]) + volts, status

    def run(self, n):
        rows, statuses = [], []
        for _ in range(n):
            r, s = self.step()
            rows.append(r)
            statuses.append(s)
        return np.array(rows), statuses

    def close(self):
        for inst, _md in self.fmus.values():
            inst.close()


# E5 with radius 4 µm: the legs run into their voltage bounds every half turn, so OSQP
# is active on hundreds of steps between 0.5 s and 1 s.
SATURATING = {"scenario": 5, "amplitude_scale": 1.6}


def _state_roundtrip(loop: Loop, fresh_factory):
    loop.run(5000)  # to t = 0.5 s
    names = list(loop.fmus)
    states = {n: loop.fmus[n][0].slave.getFMUstate() for n in names}
    blobs = {n: loop.fmus[n][0].slave.serializeFMUstate(states[n]) for n in names}
    first, status = loop.run(5000)  # to 1 s
    assert sum(1 for s in status if s >= 1) > 100  # OSQP really was active in this stretch
    for n in names:
        loop.fmus[n][0].slave.setFMUstate(states[n])
    loop.k = 5000
    again, _ = loop.run(5000)
    np.testing.assert_array_equal(again, first)
    fresh = fresh_factory()
    fresh.run(1)  # any state at all, then overwritten
    for n in names:
        slave = fresh.fmus[n][0].slave
        slave.setFMUstate(slave.deSerializeFMUstate(blobs[n]))
    fresh.k = 5000
    restored, _ = fresh.run(5000)
    np.testing.assert_array_equal(restored, first)
    fresh.close()


def test_fmu_state_restore_bit_for_bit(fmu_dir):
    loop = Loop(fmu_dir, trajectory=SATURATING)
    try:
        _state_roundtrip(loop, lambda: Loop(fmu_dir, trajectory=SATURATING))
    finally:
        loop.close()


def test_fmi2_reset_reruns_bit_for_bit(fmu_dir):
    loop = Loop(fmu_dir, controller="PID")
    try:
        first, _ = loop.run(1500)
        for inst, _md in loop.fmus.values():
            inst.slave.reset()
        loop.init()
        again, _ = loop.run(1500)
        np.testing.assert_array_equal(again, first)
    finally:
        loop.close()


def test_nan_input_is_fmi2error_with_log(fmu_dir):
    md = read_model_description(str(fmu_dir / "StagePlant.fmu"))
    inst = FmuInstance("plant", fmu_dir / "StagePlant.fmu", md)
    try:
        inst.setup(0.0, None)
        inst.enter_initialization()
        inst.exit_initialization()
        vr = next(v.valueReference for v in md.modelVariables if v.name == "V_2")
        with pytest.raises(FmuCallError) as info:
            inst.set_values("Real", [vr], [math.nan])
        assert "V_2 = nan is not a finite number" in info.value.log[-1]
        with pytest.raises(FmuCallError) as info:  # the error state (docs/interfaces.md §1) until a reset
            inst.do_step(0.0, 1e-4)
        assert "fmi2DoStep: not allowed in state 'error'" in info.value.log[-1]
        inst.reset()
        inst.setup(0.0, None)
        inst.enter_initialization()
        inst.exit_initialization()
        inst.do_step(0.0, 1e-4)  # usable again after fmi2Reset, the output finite
        out = inst.get_values("Real", [v.valueReference for v in md.modelVariables if v.causality == "output"])
        assert all(math.isfinite(x) for x in out)
    finally:
        inst.close()


@pytest.mark.parametrize(
    ("fmu", "name", "value", "message"),
    [
        ("DMPC", "Np", 0, "Np = 0 is below its minimum 1"),
        ("StagePlant", "parameter_overrides", "zeta = 1.5", "'zeta' must lie in (0, 1), got 1.5"),
        ("DMPC", "parameter_overrides", "m_p = -1.0", "'m_p' must be > 0, got -1.0"),
        ("PID", "parameter_overrides", "k_t = 'stiff'", "outside the subset"),
        ("Trajectory", "scenario", 11, "scenario = 11 is above its maximum 10"),
    ],
)
def test_out_of_range_parameter_is_fmi2error(fmu_dir, fmu, name, value, message):
    md = read_model_description(str(fmu_dir / f"{fmu}.fmu"))
    inst = FmuInstance(fmu, fmu_dir / f"{fmu}.fmu", md)
    try:
        with pytest.raises(FmuCallError) as info:
            inst.set_value(name, value)
            inst.setup(0.0, None)
            inst.enter_initialization()
            inst.exit_initialization()
        assert any(message in line for line in info.value.log), info.value.log
    finally:
        inst.close()


@pytest.mark.parametrize("fmu", ["DMPC", "PID"])
def test_controller_refuses_another_step(fmu_dir, fmu):
    md = read_model_description(str(fmu_dir / f"{fmu}.fmu"))
    inst = FmuInstance(fmu, fmu_dir / f"{fmu}.fmu", md)
    try:
        inst.setup(0.0, None)
        inst.enter_initialization()
        inst.exit_initialization()
        with pytest.raises(FmuCallError) as info:
            inst.do_step(0.0, 1e-3)
        assert "communication step 0.001 s differs from sample_time = 0.0001 s" in info.value.log[-1]
    finally:
        inst.close()


def test_controller_design_model_takes_parameter_overrides(fmu_dir):
    """A sweep varies the DMPC's design model through parameter_overrides; the plant stays nominal."""
    from stage6dof.harness.master import Master
    from stage6dof.harness.scenarios import RunSpec, build_system

    base = build_system(RunSpec("e5", "dmpc", preview=0, duration_s=0.02), load_parameters(), fmu_dir)
    nominal = Master(base).run().rows()
    heavier = Master(base.with_parameters("controller", parameter_overrides="m_p = 0.3")).run().rows()
    same = Master(base.with_parameters("controller", parameter_overrides="")).run().rows()
    np.testing.assert_array_equal(same, nominal)
    assert np.max(np.abs(heavier - nominal)) > 1e-9  # another design model, another loop


def _controller_input(x_ref: float) -> np.ndarray:
    names = [f"{a}_ref" for a in POSE_AXES] + [f"{a}_meas" for a in POSE_AXES]
    dtype = [("time", float)] + [(n, float) for n in names]
    row = (x_ref, 0, 0, 0, 0, 0) + (0,) * 6
    return np.array([(0.0, *row), (1.0, *row)], dtype=dtype)


def test_pid_alone_integrates_the_leg_error(fmu_dir):
    """A constant 1 nm X error: V_2 ramps at k_i,2 · (√3/2 · 1 nm) per second, V_3 the other way."""
    from fmpy import read_model_description as rmd

    start = {v.name: float(v.start) for v in rmd(str(fmu_dir / "PID.fmu")).modelVariables if v.name.startswith("k_i_")}
    res = simulate_fmu(
        str(fmu_dir / "PID.fmu"),
        stop_time=0.01,
        output_interval=1e-4,
        input=_controller_input(1e-9),
        output=["V_1", "V_2", "V_3"],
    )
    n = res["time"].size - 1  # steps done
    slope = start["k_i_2"] * (np.sqrt(3) / 2 * 1e-9) * 1e-4  # V per step
    assert res["V_2"][-1] - 50.0 == pytest.approx(n * slope, rel=1e-9)
    assert res["V_3"][-1] - 50.0 == pytest.approx(-n * slope, rel=1e-9)
    assert res["V_1"][-1] == pytest.approx(50.0, abs=1e-9)


def test_dmpc_alone_moves_the_legs_within_bounds(fmu_dir):
    p = load_parameters()
    res = simulate_fmu(
        str(fmu_dir / "DMPC.fmu"),
        stop_time=0.01,
        output_interval=1e-4,
        input=_controller_input(1e-6),
        output=[f"V_{i}" for i in range(1, 7)] + ["solver_status"],
    )
    v = np.array([res[f"V_{i}"] for i in range(1, 7)]).T
    assert v[-1, 1] > p.actuator.V_bias + 1.0 and v[-1, 2] < p.actuator.V_bias - 1.0  # +x: leg 2 out, leg 3 in
    du = np.abs(np.diff(v, axis=0))
    assert np.all(du <= np.array(DMPCDefaults.of(p).du_max) + 1e-9)
    assert np.all((v >= p.actuator.V_min) & (v <= p.actuator.V_max))
