"""Bounded work per doStep: every call checks its arguments, at the first step and after (INTERFACES.md §1).

On every FMU, h = 0, −h, NaN and ±inf return fmi2Error (and a log line naming the
argument) without work; a communication point other than the instance's current time
does too; the controllers refuse h ≠ sample_time at every step (the Trajectory when it
leads); the plant refuses a step whose sub-steps exceed the documented limit, naming h
and the limit; ``max_substep_s`` below its minimum is refused at initialisation.
"""

from __future__ import annotations

import ctypes
import math

import pytest
from fmpy import read_model_description

from stage6dof.plant_model.conventions import FMU_NAMES
from tests.fmi2_driver import ERROR, OK, Binary, Instance, unpack

H = 1e-4
NAMES = FMU_NAMES


@pytest.fixture(scope="module")
def fmus(fmu_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dostep")
    out = {}
    for name in NAMES:
        folder = unpack(fmu_dir / f"{name}.fmu", tmp / name)
        guid = read_model_description(str(folder / "modelDescription.xml")).guid
        out[name] = (Binary(folder / "binaries" / "linux64" / f"{name}.so"), guid, folder)
    return out


def _ready(fmus, name: str, steps: int, params: dict[str, int] | None = None) -> Instance:
    binary, guid, folder = fmus[name]
    inst = Instance(binary, guid, folder)
    md = read_model_description(str(folder / "modelDescription.xml"))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    for pname, value in (params or {}).items():
        assert inst.f("SetInteger", (ctypes.c_uint * 1)(vrs[pname]), 1, (ctypes.c_int * 1)(value)) == OK
    inst.to_step_mode()
    for _ in range(steps):
        assert inst.do_step(H) == OK, inst.messages()
    inst.log.clear()
    return inst


@pytest.mark.parametrize("steps", [0, 3], ids=["first step", "after three"])
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("h", [0.0, -H, math.nan, math.inf, -math.inf], ids=["0", "-h", "nan", "inf", "-inf"])
def test_a_step_that_is_not_finite_and_positive_is_refused(fmus, name, steps, h):
    inst = _ready(fmus, name, steps)
    try:
        assert inst.f("DoStep", inst.time, h, 1) == ERROR
        assert "communicationStepSize" in inst.messages() and "must be finite and > 0" in inst.messages()
    finally:
        inst.free()


@pytest.mark.parametrize("steps", [0, 3], ids=["first step", "after three"])
@pytest.mark.parametrize("name", NAMES)
def test_a_communication_point_other_than_the_current_time_is_refused(fmus, name, steps):
    inst = _ready(fmus, name, steps)
    try:
        for t in (inst.time + H, inst.time - H, math.nan):
            inst.log.clear()
            assert inst.f("DoStep", t, H, 1) == ERROR
            assert "is not the instance's current time" in inst.messages()
            assert inst.f("Reset") == OK
            inst.to_step_mode()
    finally:
        inst.free()


@pytest.mark.parametrize("steps", [0, 3], ids=["first step", "after three"])
@pytest.mark.parametrize(("name", "params"), [("DMPC", {}), ("PID", {}), ("Trajectory", {"lead_samples": 10})])
def test_the_controllers_and_a_leading_trajectory_refuse_another_step(fmus, name, params, steps):
    inst = _ready(fmus, name, steps, params)
    try:
        assert inst.f("DoStep", inst.time, 2 * H, 1) == ERROR
        assert "differs from sample_time" in inst.messages()
    finally:
        inst.free()


def test_a_trajectory_without_lead_takes_any_positive_step(fmus):
    inst = _ready(fmus, "Trajectory", 1)
    try:
        assert inst.do_step(2.5 * H) == OK and inst.do_step(0.3 * H) == OK, inst.messages()
    finally:
        inst.free()


@pytest.mark.parametrize("steps", [0, 3], ids=["first step", "after three"])
def test_the_plant_refuses_a_step_beyond_its_sub_step_limit(fmus, steps):
    inst = _ready(fmus, "StagePlant", steps)
    try:
        assert inst.f("DoStep", inst.time, 1e9, 1) == ERROR
        text = inst.messages()
        assert "1000000000.0 s" in text and "more than the limit of 1000000 per step" in text
        assert inst.f("Reset") == OK
        inst.to_step_mode()
        assert inst.do_step(2.5e-3) == OK, inst.messages()  # a long step within the limit: sub-steps
    finally:
        inst.free()


def test_max_substep_below_its_minimum_is_refused_at_initialisation(fmus):
    binary, guid, folder = fmus["StagePlant"]
    inst = Instance(binary, guid, folder)
    try:
        md = read_model_description(str(folder / "modelDescription.xml"))
        vr = next(v.valueReference for v in md.modelVariables if v.name == "parameter_overrides")
        text = ctypes.c_char_p(b"max_substep_s = 1e-12")
        assert inst.f("SetString", (ctypes.c_uint * 1)(vr), 1, (ctypes.c_char_p * 1)(text.value)) == OK
        assert inst.setup() == OK and inst.f("EnterInitializationMode") == OK
        assert inst.f("ExitInitializationMode") == ERROR
        assert "'max_substep_s' must be >= 1e-07 s, got 1e-12" in inst.messages()
    finally:
        inst.free()
