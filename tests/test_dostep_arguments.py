"""Bounded work per doStep: every call checks its arguments, at the first step and after (docs/interfaces.md §1).

On every FMU, Python and native FMI 2.0 (FMI 3.0: tests/test_fmi3_conformance.py),
h = 0, −h, NaN and ±inf return fmi2Error (and a log line naming the argument) without
work; a communication point other than the instance's current time does too; the
controllers refuse h ≠ sample_time at every step (the Trajectory when it leads); the
plant refuses a step whose sub-steps exceed the documented limit, naming h, the sub-step
count, max_substep_s and the limit, before any sub-step; ``max_substep_s`` below its
minimum is refused at initialisation.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.fmus.kinds import FMI2_KINDS
from stage6dof.plant_model.conventions import FMU_NAMES
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.fmi2_driver import ERROR, OK, Binary, Instance, unpack

H = 1e-4
NAMES = FMU_NAMES
KINDS = FMI2_KINDS


@pytest.fixture(scope="module")
def all_fmus(fmu_dir, native_fmu_dir, tmp_path_factory):
    """kind → name → (binary, GUID, unpacked folder): the Python and the native FMI 2.0 FMUs."""
    tmp = tmp_path_factory.mktemp("dostep")
    out: dict[str, dict] = {}
    for kind, where in (("python", fmu_dir), ("native", native_fmu_dir)):
        out[kind] = {}
        for name in NAMES:
            folder = unpack(where / f"{name}.fmu", tmp / kind / name)
            guid = read_model_description(str(folder / "modelDescription.xml")).guid
            out[kind][name] = (Binary(folder / "binaries" / "linux64" / f"{name}.so"), guid, folder)
    return out


@pytest.fixture(params=KINDS)
def fmus(all_fmus, request):
    """name → (binary, GUID, folder) of one kind (FMI 3.0's do-step checks: tests/test_fmi3_conformance.py)."""
    return all_fmus[request.param]


def _kind(fmus) -> str:
    return "native" if fmus["StagePlant"][2].parent.name == "native" else "python"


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


# what each kind's refusal of h = 1e9 s says: h, the sub-steps it needs, max_substep_s, the limit
BEYOND_LIMIT = {
    "python": (
        "a step of 1000000000.0 s needs 1e+13 sub-steps of max_substep_s = 0.0001 s",
        "limit of 1000000 per step",
    ),
    "native": (
        "step h = 1e+09 s needs 9999999999990 sub-steps of at most max_substep_s = 0.0001 s",
        "more than S6D_PLANT_MAX_SUBSTEPS = 1000000",
    ),
}


@pytest.mark.parametrize("steps", [0, 3], ids=["first step", "after three"])
def test_the_plant_refuses_a_step_beyond_its_sub_step_limit(fmus, steps):
    inst = _ready(fmus, "StagePlant", steps)
    try:
        assert inst.f("DoStep", inst.time, 1e9, 1) == ERROR
        text = inst.messages()
        for part in BEYOND_LIMIT[_kind(fmus)]:
            assert part in text, (part, text)
        assert "File " not in text and ", line " not in text, text  # an input error, not a traceback
        assert inst.f("Reset") == OK
        inst.to_step_mode()
        assert inst.do_step(2.5e-3) == OK, inst.messages()  # a long step within the limit: sub-steps
    finally:
        inst.free()


def test_the_python_plant_refuses_a_step_beyond_the_limit_before_any_work():
    """The refusal comes before a sub-step: time, state and noise stream as they were (the
    native plant's: tests/test_native_plant.py, its saved fields unchanged)."""
    plant = StagePlant(load_parameters(overrides="noise = true"), seed=3)
    for _ in range(3):
        plant.step([50.0] * 6, H)
    before = plant.snapshot()
    with pytest.raises(ValueError, match=r"needs 1e\+13 sub-steps of max_substep_s = 0.0001 s, more than the limit"):
        plant.step([50.0] * 6, 1e9)
    after = plant.snapshot()
    assert after["time"] == before["time"] == pytest.approx(3 * H)
    for key, value in before.items():
        assert np.array_equal(np.asarray(after[key]), np.asarray(value)), key


MIN_SUBSTEP = {
    "python": "'max_substep_s' must be >= 1e-07 s, got 1e-12",
    "native": "parameter 'max_substep_s' = 1e-12 s must be >= 1e-07 s",
}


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
        assert MIN_SUBSTEP[_kind(fmus)] in inst.messages(), inst.messages()
    finally:
        inst.free()


# Overrides whose model would be ill-conditioned: m = 1e300 kg (or kg m²) once gave a finite
# discretised plant whose computed spectral radius was above 1. Both kinds now refuse such a
# magnitude before any matrix is built (docs/limits.md §3: every float entry within ±1e15),
# naming the parameter, the bound and the value.
UNSTABLE = {"m_p = 1e300": "m_p", "I_x = 1e300": "I_x"}


@pytest.mark.parametrize("overrides", list(UNSTABLE))
def test_overrides_of_an_ill_conditioned_plant_are_refused_at_initialisation(fmus, overrides):
    binary, guid, folder = fmus["StagePlant"]
    name = UNSTABLE[overrides]
    inst = Instance(binary, guid, folder)
    try:
        md = read_model_description(str(folder / "modelDescription.xml"))
        vr = next(v.valueReference for v in md.modelVariables if v.name == "parameter_overrides")
        text = (ctypes.c_char_p * 1)(overrides.encode())
        assert inst.f("SetString", (ctypes.c_uint * 1)(vr), 1, text) == OK
        assert inst.setup() == OK and inst.f("EnterInitializationMode") == OK
        assert inst.f("ExitInitializationMode") == ERROR
        said = inst.messages()
        assert f"parameter '{name}' must lie within \u00b11e+15, got 1e+300" in said, said
        assert inst.do_step(H) == ERROR  # no plant: the error state
    finally:
        inst.free()
