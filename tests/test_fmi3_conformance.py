"""The FMI 3.0 glue, call by call (FMI 3.0 §2.3, §4.2; docs/interfaces.md §1, §5).

For every FMI 3.0 FMU of ours (plant_model.conventions.FMU_NAMES), an instance is brought to each state —
Instantiated, Initialization Mode, Step Mode, Terminated, error — and every FMI 3.0 function
is called with valid arguments: what the state machine forbids (with docs/interfaces.md §1's
error state; everything of Event Mode, Configuration Mode, clocks, Model Exchange and
Scheduled Execution in every state) returns fmi3Error with a log line naming the call and
the state; what it allows does not meet the state machine; the process survives.
Instantiation refuses another token, another FMU's resources, eventModeUsed and
intermediate variables. Array access checks nValues, types and the value references, and a
refused set stores nothing. fmi3DoStep answers its output arguments (no event, no
termination, no early return, lastSuccessfulTime = t + h) and refuses steps past stopTime.
The FMU state reruns bit for bit in the same instance, a fresh one and a fresh process;
crafted bytes are refused, naming why, and a good state recovers the instance.
"""

from __future__ import annotations

import ctypes
import math
import struct
import subprocess
import sys
from ctypes import byref, c_bool, c_char_p, c_double, c_int, c_int32, c_size_t, c_uint64, c_void_p
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.fmus import fmi3
from stage6dof.plant_model.conventions import FMU_NAMES
from tests.fmi2_driver import unpack
from tests.fmi3_driver import ERROR, OK, Binary, Instance, doubles, step_rows, variables_of, vrs
from tests.test_fmu_state import _crafted, _reasons, _with_crc

ROOT = Path(__file__).resolve().parents[1]
NAMES = FMU_NAMES
STATES = ("instantiated", "initialization mode", "step mode", "terminated", "error")
ALL = set(STATES)
ALIVE = ALL - {"error"}
SETS = {"instantiated", "initialization mode", "step mode"}
DERIVATIVES = {"initialization mode", "step mode", "terminated"}
NEVER: set[str] = set()
OTHER_TYPES = ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "Binary")
CLOCKS = (
    "GetClock",
    "SetClock",
    "GetIntervalDecimal",
    "GetIntervalFraction",
    "GetShiftDecimal",
    "GetShiftFraction",
    "SetIntervalDecimal",
    "SetIntervalFraction",
    "SetShiftDecimal",
    "SetShiftFraction",
)
MODEL_EXCHANGE = (
    "EnterContinuousTimeMode",
    "CompletedIntegratorStep",
    "SetTime",
    "SetContinuousStates",
    "GetContinuousStateDerivatives",
    "GetEventIndicators",
    "GetContinuousStates",
    "GetNominalsOfContinuousStates",
    "GetNumberOfEventIndicators",
    "GetNumberOfContinuousStates",
)

# call → the states it is allowed in (the gets in Instantiated: the start values, FMI 3.0 §2.3)
ALLOWED: dict[str, set[str]] = {
    "SetDebugLogging": ALL,
    "EnterInitializationMode": {"instantiated"},
    "ExitInitializationMode": {"initialization mode"},
    "EnterEventMode": NEVER,
    "Terminate": {"step mode"},
    "Reset": ALL,
    **{f"Get{t}": ALL for t in ("Float64", "Int32", "Boolean", "String", *OTHER_TYPES)},  # in error: debugging
    **{f"Set{t}": SETS for t in ("Float64", "Int32", "Boolean", "String", *OTHER_TYPES)},
    "GetNumberOfVariableDependencies": ALIVE,
    "GetVariableDependencies": ALIVE,
    "GetFMUState": ALL,
    "SetFMUState": ALL,
    "FreeFMUState": ALL,
    "SerializedFMUStateSize": ALL,
    "SerializeFMUState": ALL,
    "DeserializeFMUState": ALL,
    "GetDirectionalDerivative": DERIVATIVES,
    "GetAdjointDerivative": DERIVATIVES,
    "EnterConfigurationMode": NEVER,
    "ExitConfigurationMode": NEVER,
    **{c: NEVER for c in CLOCKS},
    "EvaluateDiscreteStates": NEVER,
    "UpdateDiscreteStates": NEVER,
    **{c: NEVER for c in MODEL_EXCHANGE},
    "EnterStepMode": NEVER,
    "GetOutputDerivatives": {"step mode", "terminated"},
    "DoStep": {"step mode"},
    "ActivateModelPartition": NEVER,
}
# allowed calls refused by what the model description declares absent, not by the state machine
NOT_OK_WHEN_ALLOWED = {
    c: ERROR
    for c in (
        "GetNumberOfVariableDependencies",
        "GetVariableDependencies",
        "GetDirectionalDerivative",
        "GetAdjointDerivative",
        "GetOutputDerivatives",
    )
}
FIXED_PARAMETER_SETS = {"SetInt32", "SetBoolean", "SetString"}  # refused by the model in step mode


class Subject:
    """One FMI 3.0 FMU under test: how to bring an instance into each state."""

    def __init__(self, name: str, folder: Path) -> None:
        self.name, self.folder = name, folder
        self.md = read_model_description(str(folder / "modelDescription.xml"))
        self.token = self.md.guid
        self.binary = Binary(folder / "binaries" / fmi3.LINUX / f"{name}.so")
        self.vars = variables_of(folder)
        self.starts = {v.valueReference: v.start for v in self.md.modelVariables}
        self._good: bytes | None = None

    def instance(self) -> Instance:
        inst = Instance(self.binary, self.token, self.folder)
        assert inst.c, inst.messages()
        return inst

    def good_state(self) -> bytes:
        """A state in Step Mode after one step."""
        if self._good is None:
            inst = self.instance()
            inst.to_step_mode()
            assert inst.do_step(self.vars.step_s)[0] == OK, inst.messages()
            self._good = inst.get_state_bytes()
            inst.free()
        return self._good

    def bring(self, inst: Instance, state: str) -> None:
        inst.log.clear()
        if state != "instantiated":
            assert inst.enter_init() == OK, inst.messages()
        if state in ("step mode", "terminated", "error"):
            assert inst.f("ExitInitializationMode") == OK, inst.messages()
        if state == "terminated":
            assert inst.f("Terminate") == OK, inst.messages()
        elif state == "error":
            assert inst.do_step(-1.0)[0] == ERROR
        inst.log.clear()


@pytest.fixture(scope="module")
def subjects(native_fmu_dirs, tmp_path_factory) -> dict[str, Subject]:
    tmp = tmp_path_factory.mktemp("fmi3_conformance")
    return {n: Subject(n, unpack(native_fmu_dirs["fmi3"] / f"{n}.fmu", tmp / n)) for n in NAMES}


@pytest.fixture(scope="module")
def fmi2_plant(native_fmu_dirs, tmp_path_factory) -> Path:
    return unpack(native_fmu_dirs["native"] / "StagePlant.fmu", tmp_path_factory.mktemp("fmi2_plant") / "StagePlant")


# --------------------------------------------------------------------------------------
# one call with valid arguments


def _value_call(subject: Subject, inst: Instance, call: str) -> int:
    kind, v = call[3:], subject.vars
    if kind in OTHER_TYPES:  # no variable of ours has these types: an empty list
        return inst.f(call, None, 0, None, None, 0) if kind == "Binary" else inst.f(call, None, 0, None, 0)
    vr = {
        "Float64": v.real_out if call.startswith("Get") else v.real_in,
        "Int32": v.int32,
        "Boolean": v.boolean,
        "String": v.string,
    }[kind]
    if vr is None:
        pytest.skip(f"no {kind} variable")
    n = v.sizes[vr]
    ctype = {"Float64": c_double, "Int32": c_int32, "Boolean": c_bool, "String": c_char_p}[kind]
    if call.startswith("Get"):
        return inst.f(call, vrs(vr), 1, (ctype * n)(), n)
    start = subject.starts[vr]
    values = {
        "Float64": lambda: [float(s) for s in str(start).split()],
        "Int32": lambda: [int(start)] * n,
        "Boolean": lambda: [start in (True, "true", "1")] * n,
        "String": lambda: [(start or "").encode()] * n,
    }[kind]()
    return inst.f(call, vrs(vr), 1, (ctype * n)(*values), n)


def _state_call(subject: Subject, inst: Instance, call: str) -> int:
    if call == "GetFMUState":
        s = c_void_p()
        st = inst.f(call, byref(s))
        inst.f("FreeFMUState", byref(s))
        return st
    data, s = subject.good_state(), c_void_p()
    if call == "DeserializeFMUState":
        st = inst.f(call, data, len(data), byref(s))
        inst.f("FreeFMUState", byref(s))
        return st
    assert inst.f("DeserializeFMUState", data, len(data), byref(s)) == OK, inst.messages()
    if call == "FreeFMUState":
        return inst.f(call, byref(s))
    if call == "SetFMUState":
        st = inst.f(call, s)
    elif call == "SerializedFMUStateSize":
        st = inst.f(call, s, byref(c_size_t()))
    else:
        st = inst.f(call, s, ctypes.create_string_buffer(len(data)), len(data))
    inst.f("FreeFMUState", byref(s))
    return st


def _other_call(subject: Subject, inst: Instance, call: str) -> int:
    v, d1, n = subject.vars, (c_double * 8)(), subject.vars.sizes[subject.vars.real_out]
    u64 = (c_uint64 * 1)()
    args = {
        "GetNumberOfVariableDependencies": (v.real_out, byref(c_size_t())),
        "GetVariableDependencies": (v.real_out, None, None, None, None, 0),
        "GetDirectionalDerivative": (vrs(v.real_out), 1, vrs(v.real_in), 1, doubles([1.0]), 1, d1, n),
        "GetAdjointDerivative": (vrs(v.real_out), 1, vrs(v.real_in), 1, doubles([1.0] * n), n, d1, 1),
        "GetOutputDerivatives": (vrs(v.real_out), 1, (c_int32 * 1)(1), d1, n),
        "GetClock": (vrs(0), 1, (c_bool * 1)()),
        "SetClock": (vrs(0), 1, (c_bool * 1)()),
        "GetIntervalDecimal": (vrs(0), 1, d1, (c_int * 1)()),
        "GetIntervalFraction": (vrs(0), 1, u64, u64, (c_int * 1)()),
        "GetShiftDecimal": (vrs(0), 1, d1),
        "GetShiftFraction": (vrs(0), 1, u64, u64),
        "SetIntervalDecimal": (vrs(0), 1, d1),
        "SetIntervalFraction": (vrs(0), 1, u64, u64),
        "SetShiftDecimal": (vrs(0), 1, d1),
        "SetShiftFraction": (vrs(0), 1, u64, u64),
        "UpdateDiscreteStates": (*(byref(c_bool()) for _ in range(5)), byref(c_double())),
        "CompletedIntegratorStep": (True, byref(c_bool()), byref(c_bool())),
        "SetTime": (0.0,),
        "SetContinuousStates": (d1, 1),
        "GetContinuousStateDerivatives": (d1, 1),
        "GetEventIndicators": (d1, 1),
        "GetContinuousStates": (d1, 1),
        "GetNominalsOfContinuousStates": (d1, 1),
        "GetNumberOfEventIndicators": (byref(c_size_t()),),
        "GetNumberOfContinuousStates": (byref(c_size_t()),),
        "ActivateModelPartition": (0, 0.0),
    }
    return inst.f(call, *args.get(call, ()))


def _call(subject: Subject, inst: Instance, call: str) -> int:
    if call == "EnterInitializationMode":
        return inst.enter_init()
    if call == "SetDebugLogging":
        return inst.f(call, True, 0, None)
    if call == "DoStep":
        return inst.do_step(subject.vars.step_s)[0]
    if call[:3] in ("Get", "Set") and call[3:] in ("Float64", "Int32", "Boolean", "String", *OTHER_TYPES):
        return _value_call(subject, inst, call)
    if "FMUState" in call:
        return _state_call(subject, inst, call)
    return _other_call(subject, inst, call)


def _expected(subject: Subject, call: str, state: str) -> int:
    want = NOT_OK_WHEN_ALLOWED.get(call, OK)
    sets_parameter = call in FIXED_PARAMETER_SETS or (call == "SetFloat64" and subject.vars.real_in_is_parameter)
    return ERROR if sets_parameter and state == "step mode" else want  # a fixed parameter: the model's refusal


# --------------------------------------------------------------------------------------
# the table


def test_the_table_names_every_fmi3_function():
    from tests.test_fmi3 import _fmi3_function_names

    instantiate = (f"fmi3Instantiate{k}" for k in ("CoSimulation", "ModelExchange", "ScheduledExecution"))
    not_in_table = {"fmi3GetVersion", "fmi3FreeInstance", *instantiate}
    assert {f"fmi3{c}" for c in ALLOWED} == _fmi3_function_names() - not_in_table


@pytest.mark.parametrize("name", NAMES)
def test_every_call_in_every_state(subjects, name):
    subject, failures = subjects[name], []
    inst = subject.instance()
    try:
        for state in STATES:
            for call, allowed in ALLOWED.items():
                if inst.f("Reset") != OK:  # every case from a fresh instance in `state`
                    failures.append(f"{state}: fmi3Reset before {call} failed: {inst.messages()}")
                    continue
                subject.bring(inst, state)
                try:
                    st = _call(subject, inst, call)
                except pytest.skip.Exception:
                    continue
                refused_by_state = f"fmi3{call}: not allowed in state '{state}'" in inst.messages()
                if state in allowed:
                    if st != _expected(subject, call, state) or refused_by_state:
                        failures.append(f"{state}: fmi3{call} allowed, got status {st}: {inst.messages()[-300:]}")
                elif st != ERROR or not refused_by_state:
                    failures.append(f"{state}: fmi3{call} forbidden, got status {st}: {inst.messages()[-300:]}")
    finally:
        inst.free()
    assert not failures, f"{len(failures)} cases:\n" + "\n".join(failures)


def test_a_refused_call_leaves_the_error_state_only_by_a_state_or_reset(subjects):
    subject = subjects["StagePlant"]
    inst = subject.instance()
    try:
        subject.bring(inst, "step mode")
        assert inst.f("EnterEventMode") == ERROR  # no Event Mode → the error state
        assert "hasEventMode is false" in inst.messages()
        assert inst.do_step(subject.vars.step_s)[0] == ERROR
        assert "fmi3DoStep: not allowed in state 'error'" in inst.messages()
        assert inst.f("Terminate") == ERROR and inst.f("GetFloat64", vrs(0), 1, (c_double * 1)(), 1) == OK  # debugging
        assert inst.set_state_bytes(subject.good_state()) == OK  # a good state recovers it …
        inst.time = subject.vars.step_s  # … at the time it carries
        assert inst.do_step(subject.vars.step_s)[0] == OK, inst.messages()
        assert inst.f("Terminate") == OK
        assert inst.f("Reset") == OK and inst.enter_init() == OK  # and Reset starts a new run
    finally:
        inst.free()


def test_instantiation_refuses_what_this_fmu_does_not_support(subjects, fmi2_plant):
    plant = subjects["StagePlant"]
    inst = plant.instance()
    fmi2_token = read_model_description(str(fmi2_plant / "modelDescription.xml")).guid
    cases = {
        "the instantiationToken is not this binary's": lambda: inst.instantiate(fmi2_token),
        "are not this FMU's": lambda: inst.instantiate(plant.token, fmi2_plant / "resources"),
        "eventModeUsed is true": lambda: inst.instantiate(plant.token, event_mode=True),
        "requiredIntermediateVariables is not empty": lambda: inst.instantiate(plant.token, required=(9,)),
        "co-simulation only": lambda: plant.binary.lib.fmi3InstantiateModelExchange(
            b"me", plant.token.encode(), inst.resource_path(), False, False, None, inst._logger
        ),
    }
    try:
        for reason, make in cases.items():
            inst.log.clear()
            assert make() is None, reason
            assert reason in inst.messages() and inst.log[-1][0] == ERROR, (reason, inst.messages())
        assert plant.binary.lib.fmi3GetVersion() == b"3.0"
    finally:
        inst.free()


# --------------------------------------------------------------------------------------
# arrays and values


def test_array_access_checks_sizes_types_and_references_and_stores_nothing_refused(subjects):
    plant = subjects["StagePlant"]
    v = plant.vars.by_name
    inst = plant.instance()
    try:
        refused = {
            "nValues = 5, but the 1 variable(s) given have 6 value(s)": lambda: inst.f(
                "GetFloat64", vrs(v["V"]), 1, (c_double * 6)(), 5
            ),
            "seed (value reference 1) has type Int32, not Float64": lambda: inst.f(
                "GetFloat64", vrs(v["seed"]), 1, (c_double * 1)(), 1
            ),
            "V (value reference 9) has type Float64, not Float32": lambda: inst.f(
                "GetFloat32", vrs(v["V"]), 1, (ctypes.c_float * 6)(), 6
            ),
            "value reference 99 is not a variable of this FMU": lambda: inst.f(
                "GetFloat64", vrs(99), 1, (c_double * 1)(), 1
            ),
            "time (value reference 0) is the independent variable": lambda: inst.set_f64([v["time"]], [1.0]),
            "input V_3 = nan is not a finite number": lambda: inst.set_f64([v["V"]], [60, 61, math.nan, 63, 64, 65]),
            "x_meas is an output and cannot be set": lambda: inst.set_f64([v["pose_meas"]], [0.0] * 6),
            "values[0] is NULL": lambda: inst.f("SetString", vrs(v["parameter_overrides"]), 1, (c_char_p * 1)(), 1),
        }
        for reason, call in refused.items():
            assert inst.f("Reset") == OK
            inst.to_step_mode()
            assert inst.set_f64([v["V"]], [51, 52, 53, 54, 55, 56]) == OK
            inst.log.clear()
            assert call() == ERROR, reason
            assert reason in inst.messages(), (reason, inst.messages())
            assert inst.do_step(1e-4)[0] == ERROR  # the error state
            assert inst.set_state_bytes(plant.good_state()) == OK
        assert inst.f("Reset") == OK
        inst.to_step_mode()
        assert inst.set_f64([v["V"]], [51, 52, 53, 54, 55, 56]) == OK
        assert inst.set_f64([v["V"]], [60, 61, math.nan, 63, 64, 65]) == ERROR
        assert inst.set_state_bytes(plant.good_state()) == OK and inst.f("Reset") == OK
    finally:
        inst.free()


def test_values_of_every_type_round_trip_and_time_is_the_instances(subjects):
    plant = subjects["StagePlant"]
    v = plant.vars.by_name
    inst = plant.instance()
    try:
        assert inst.get_f64([v["V"], v["time"]], 7) == [50.0] * 6 + [0.0]  # Instantiated: the start values
        assert inst.f("SetInt32", vrs(v["seed"]), 1, (c_int32 * 1)(9), 1) == OK
        assert inst.f("SetBoolean", vrs(v["noise"], v["creep"]), 2, (c_bool * 2)(False, True), 2) == OK
        assert inst.f("SetString", vrs(v["parameter_overrides"]), 1, (c_char_p * 1)(b"V_bias = 40.0"), 1) == OK
        ints, bools, text = (c_int32 * 1)(), (c_bool * 2)(), (c_char_p * 1)()
        assert inst.f("GetInt32", vrs(v["seed"]), 1, ints, 1) == OK and ints[0] == 9
        assert inst.f("GetBoolean", vrs(v["noise"], v["creep"]), 2, bools, 2) == OK and list(bools) == [False, True]
        assert inst.f("GetString", vrs(v["parameter_overrides"]), 1, text, 1) == OK and text[0] == b"V_bias = 40.0"
        inst.to_step_mode()
        volts = [61.5, 62.5, 63.5, 64.5, 65.5, 66.5]
        assert inst.set_f64([v["V"]], volts) == OK and inst.get_f64([v["V"]], 6) == volts
        t = 0.0
        for h in (2.5e-4, 1e-4, 5e-5):  # lastSuccessfulTime is t + h, and the time variable holds it
            assert inst.do_step(h) == (OK, (False, False, False, t + h)), inst.messages()
            t += h
            assert inst.get_f64([v["time"]], 1) == [t]
    finally:
        inst.free()


def test_do_step_refuses_another_time_a_bad_step_and_steps_past_stop_time(subjects):
    plant = subjects["StagePlant"]
    inst = plant.instance()
    out = [byref(c_bool()) for _ in range(3)]
    cases = {
        "currentCommunicationPoint = 0.5 is not the instance's current time 0": lambda: inst.f(
            "DoStep", 0.5, 1e-4, True, *out, byref(c_double())
        ),
        "communicationStepSize = 0 must be finite and > 0": lambda: inst.f(
            "DoStep", 0.0, 0.0, True, *out, byref(c_double())
        ),
        "lastSuccessfulTime is NULL": lambda: inst.f("DoStep", 0.0, 1e-4, True, *out, None),
        "passes stopTime = 0.00029999999999999997": lambda: inst.do_step(1e-4)[0] or inst.do_step(2.5e-4)[0],
    }
    try:
        for reason, call in cases.items():
            assert inst.f("Reset") == OK and inst.enter_init(stop=3e-4) == OK and inst.f("ExitInitializationMode") == OK
            inst.log.clear()
            assert call() == ERROR, reason
            assert reason in inst.messages(), (reason, inst.messages())
        assert inst.f("Reset") == OK and inst.enter_init(stop=3e-4) == OK and inst.f("ExitInitializationMode") == OK
        assert [inst.do_step(1e-4)[0] for _ in range(3)] == [OK] * 3  # up to stopTime (within its rounding)
    finally:
        inst.free()


# --------------------------------------------------------------------------------------
# FMU state


K, N = 25, 80


def _first_run(subject: Subject) -> tuple[bytes, np.ndarray, Instance, np.ndarray]:
    """Steps 0 … K−1, the state at K, then K … N−1 (with the live instance and the inputs)."""
    v = subject.vars
    noise = np.random.default_rng(7).standard_normal((N, 0 if v.real_in_is_parameter else v.sizes[v.real_in]))
    volts = next(x.unit == "V" for x in subject.md.modelVariables if x.valueReference == v.real_in)
    u = 50.0 + 30.0 * noise if volts else 1e-6 * noise  # voltages, or a pose (a reference of a few µm)
    inst = subject.instance()
    if v.int32 is not None and "seed" in v.by_name:  # noise on with a seed of its own: the state carries the stream
        assert inst.f("SetInt32", vrs(v.by_name["seed"]), 1, (c_int32 * 1)(3), 1) == OK
    inst.to_step_mode()
    step_rows(inst, v, u[:K], 0)
    state = inst.get_state_bytes()
    return state, step_rows(inst, v, u, K), inst, u


@pytest.mark.parametrize("name", NAMES)
def test_restore_reruns_bit_for_bit_in_process_and_in_a_fresh_one(subjects, name, tmp_path):
    subject = subjects[name]
    state, first, inst, u = _first_run(subject)
    try:
        assert inst.set_state_bytes(state) == OK, inst.messages()  # rollback of the same instance
        again = step_rows(inst, subject.vars, u, K)
    finally:
        inst.free()
    assert np.array_equal(first, again) and np.ptp(first, axis=0).max() > 0
    other = subject.instance()
    try:
        other.to_step_mode()
        assert other.set_state_bytes(state) == OK
        assert np.array_equal(first, step_rows(other, subject.vars, u, K))  # a fresh instance
    finally:
        other.free()
    (tmp_path / "state.bin").write_bytes(state)
    np.save(tmp_path / "inputs.npy", u)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tests.fmi3_driver",
            str(subject.folder),
            name,
            str(tmp_path / "state.bin"),
            str(tmp_path / "inputs.npy"),
            str(K),
            str(tmp_path / "out.npy"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert np.array_equal(first, np.load(tmp_path / "out.npy"))  # a fresh process


def test_crafted_states_are_refused_and_a_good_one_recovers(subjects, fmi2_plant):
    subject = subjects["StagePlant"]
    good, first, inst, u = _first_run(subject)
    fmi2 = read_model_description(str(fmi2_plant / "modelDescription.xml"))
    from tests.fmi2_driver import Binary as Binary2
    from tests.fmi2_driver import Instance as Instance2

    twin = Instance2(Binary2(fmi2_plant / "binaries" / "linux64" / "StagePlant.so"), fmi2.guid, fmi2_plant)
    twin.to_step_mode()
    fmi2_state = twin.get_state_bytes()  # the same records, the FMI 2.0 FMU's GUID
    twin.free()
    crafted = _crafted(good, fmi2_state)
    mode_at = 8 + 4 + 4 + struct.unpack_from("<I", good, 12)[0] + 8
    step_failed = bytearray(good[:-4])
    struct.pack_into("<I", step_failed, mode_at, 4)
    crafted["mode 4"] = _with_crc(bytes(step_failed))
    reasons = {**_reasons(), "mode 4": "mode 4 (step failed) is no state of an FMI 3.0 instance"}
    try:
        for label, data in crafted.items():
            inst.log.clear()
            assert inst.set_state_bytes(data) == ERROR, label
            assert reasons[label] in inst.messages(), (label, inst.messages())
            assert inst.do_step(1e-4)[0] == ERROR  # the error state…
            assert inst.set_state_bytes(good) == OK, inst.messages()  # …which a good state leaves
        assert np.array_equal(step_rows(inst, subject.vars, u, K), first)  # nothing of it changed
    finally:
        inst.free()
