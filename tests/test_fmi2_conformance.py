"""The FMI 2.0 state machine, call by call, in every state (FMI 2.0 §4.2.4; docs/interfaces.md §1, §5).

For each of the four FMUs, Python and native (``native/<Model>``: the C twins behind the
same glue, fmus/native.py), and for a tiny C model behind that glue
(tests/fixtures/c_model/counter_model.c), an instance is brought to each state —
instantiated, initialisation mode, step mode, terminated, error — and every call is made
with valid arguments: what the standard forbids in that state returns fmi2Error with a
log line naming the call and the state (and puts the instance into the error state);
what it allows does not meet the state machine. The process survives every case.
fmi2SetupExperiment refuses a startTime or tolerance that is not finite and >= 0 and a
defined stopTime that is not finite and >= startTime, naming it (the error state).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from collections.abc import Callable
from ctypes import POINTER, byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

import pytest
from fmpy import read_model_description

from stage6dof.fmus import binary as fmu_binary
from stage6dof.plant_model.conventions import FMU_NAMES
from tests.fmi2_driver import DISCARD, ERROR, OK, Binary, Instance, unpack, variables_of

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "fmus" / "c"
FIXTURE = ROOT / "tests" / "fixtures" / "c_model" / "counter_model.c"
COUNTER_GUID = "{c0ffee00-0000-4000-8000-000000000001}"

FMUS = FMU_NAMES
STATES = ("instantiated", "initialization mode", "step mode", "terminated", "error")
ALL = set(STATES)
ALIVE = ALL - {"error"}
GETS = {"initialization mode", "step mode", "terminated"}
ERROR_GETS = GETS | {"error"}  # the getters, for debugging (FMI 2.0 §4.2.4)
SETS = {"instantiated", "initialization mode", "step mode"}

# call → the states the standard (with docs/interfaces.md §1's error state) allows it in
ALLOWED: dict[str, set[str]] = {
    "SetDebugLogging": ALL,
    "SetupExperiment": {"instantiated"},
    "EnterInitializationMode": {"instantiated"},
    "ExitInitializationMode": {"initialization mode"},
    "Terminate": {"step mode"},
    "Reset": ALL,
    "GetReal": ERROR_GETS,
    "GetInteger": ERROR_GETS,
    "GetBoolean": ERROR_GETS,
    "GetString": ERROR_GETS,
    "SetReal": SETS,
    "SetInteger": SETS,
    "SetBoolean": SETS,
    "SetString": SETS,
    "GetFMUstate": ALL,
    "SetFMUstate": ALL,
    "FreeFMUstate": ALL,
    "SerializedFMUstateSize": ALL,
    "DeSerializeFMUstate": ALL,
    "DoStep": {"step mode"},
    "CancelStep": set(),
    "GetStatus": {"step mode", "terminated"},
    "GetRealStatus": {"step mode", "terminated"},
    "GetBooleanStatus": {"step mode", "terminated"},
    "GetDirectionalDerivative": GETS,
}
# allowed calls whose result is not OK for a reason of the model, not of the state machine
NOT_OK_WHEN_ALLOWED = {"GetStatus": DISCARD, "GetDirectionalDerivative": ERROR}
FIXED_PARAMETER_SETS = {"SetInteger", "SetBoolean", "SetString"}  # refused by the model in step mode


# --------------------------------------------------------------------------------------
# the binaries under test


def _counter_fmu(tmp: Path) -> Path:
    folder = tmp / "Counter"
    (folder / "resources").mkdir(parents=True)
    (folder / "resources" / "fmu_guid.txt").write_text(COUNTER_GUID + "\n")
    so = folder / "binaries" / "linux64" / "Counter.so"
    so.parent.mkdir(parents=True)
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", "-fvisibility=hidden"]
    includes = [f'-DS6D_FMU_GUID="{COUNTER_GUID}"', *fmu_binary.include_flags()]
    files = [str(C_DIR / n) for n in ("s6d_fmi2.c", "s6d_glue.c", "s6d_state.c", "s6d_mem.c")] + [str(FIXTURE)]
    cmd = ["gcc", *flags, *includes, *files, "-o", str(so), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return folder


class Subject:
    """One FMU binary under test: how to bring an instance into each state."""

    def __init__(self, name: str, folder: Path, guid: str, variables: Callable[[], object]) -> None:
        self.name, self.folder, self.guid = name, folder, guid
        self.binary = Binary(folder / "binaries" / "linux64" / f"{name.split('/')[-1]}.so")
        self.vars = variables()
        self._good_state: bytes | None = None

    def good_state(self) -> bytes:
        """A state in step mode after one step (for the SetFMUstate / DeSerialize calls)."""
        if self._good_state is None:
            inst = self.instance()
            inst.to_step_mode()
            assert inst.do_step(self.vars.step_s) == OK, inst.messages()
            self._good_state = inst.get_state_bytes()
            inst.free()
        return self._good_state

    def instance(self) -> Instance:
        inst = Instance(self.binary, self.guid, self.folder)
        assert inst.c, inst.messages()
        return inst

    def bring(self, inst: Instance, state: str) -> None:
        inst.log.clear()
        if state == "instantiated":
            return
        assert inst.setup() == OK and inst.f("EnterInitializationMode") == OK, inst.messages()
        if state == "initialization mode":
            return
        assert inst.f("ExitInitializationMode") == OK, inst.messages()
        if state == "terminated":
            assert inst.f("Terminate") == OK, inst.messages()
        elif state == "error":
            assert inst.f("DoStep", 0.0, -1.0, 1) == ERROR
        inst.log.clear()


@pytest.fixture(scope="module")
def subjects(fmu_dir, native_fmu_dir, tmp_path_factory) -> dict[str, Subject]:
    tmp = tmp_path_factory.mktemp("conformance")
    out = {}
    for prefix, where in (("", fmu_dir), ("native/", native_fmu_dir)):
        for model in FMUS:
            name = prefix + model
            folder = unpack(where / f"{model}.fmu", tmp / name)
            guid = read_model_description(str(folder / "modelDescription.xml")).guid
            out[name] = Subject(name, folder, guid, lambda f=folder: variables_of(f))
    if shutil.which("gcc"):
        from tests.fmi2_driver import Variables

        folder = _counter_fmu(tmp)
        out["Counter"] = Subject("Counter", folder, COUNTER_GUID, lambda: Variables(0, 1, 6, 4, 5, 1e-3))
    return out


# --------------------------------------------------------------------------------------
# one call with valid arguments


def _call(subject: Subject, inst: Instance, call: str) -> int:
    v = subject.vars
    one = c_uint * 1
    if call in (
        "SetupExperiment",
        "EnterInitializationMode",
        "ExitInitializationMode",
        "Terminate",
        "Reset",
        "CancelStep",
    ):
        return inst.setup() if call == "SetupExperiment" else inst.f(call)
    if call == "SetDebugLogging":
        return inst.f(call, 1, 0, None)
    if call == "DoStep":
        return inst.f(call, inst.time, v.step_s, 1)
    if call.startswith(("Get", "Set")) and call[3:] in ("Real", "Integer", "Boolean", "String"):
        return _value_call(inst, call, v, one)
    if call == "GetFMUstate":
        s = c_void_p()
        st = inst.f(call, byref(s))
        inst.f("FreeFMUstate", byref(s))
        return st
    if call in ("SetFMUstate", "FreeFMUstate", "SerializedFMUstateSize"):
        return _with_state(subject, inst, call)
    if call == "DeSerializeFMUstate":
        data, s = subject.good_state(), c_void_p()
        st = inst.f(call, data, len(data), byref(s))
        if s:
            inst.f("FreeFMUstate", byref(s))
        return st
    if call == "GetStatus":
        return inst.f(call, 0, byref(c_int()))
    if call == "GetRealStatus":
        return inst.f(call, 2, byref(c_double()))  # fmi2LastSuccessfulTime
    if call == "GetBooleanStatus":
        return inst.f(call, 3, byref(c_int()))  # fmi2Terminated
    if call == "GetDirectionalDerivative":
        return inst.f(call, one(v.real_out), 1, one(v.real_in), 1, (c_double * 1)(1.0), (c_double * 1)())
    raise AssertionError(call)


def _value_call(inst: Instance, call: str, v, one) -> int:
    kind = call[3:]
    vr = {
        "Real": v.real_out if call.startswith("Get") else v.real_in,
        "Integer": v.integer,
        "Boolean": v.boolean,
        "String": v.string,
    }[kind]
    if vr is None:
        pytest.skip(f"no {kind} variable")
    ctype = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": c_char_p}[kind]
    if call.startswith("Get"):
        return inst.f(call, one(vr), 1, (ctype * 1)())
    start = {"Real": 0.0, "Integer": v.integer_start, "Boolean": 0, "String": b""}[kind]
    return inst.f(call, one(vr), 1, (ctype * 1)(start))


def _with_state(subject: Subject, inst: Instance, call: str) -> int:
    data, s = subject.good_state(), c_void_p()
    assert inst.f("DeSerializeFMUstate", data, len(data), byref(s)) == OK, inst.messages()
    if call == "SetFMUstate":
        st = inst.f(call, s)
    elif call == "SerializedFMUstateSize":
        st = inst.f(call, s, byref(c_size_t()))
    else:
        return inst.f(call, byref(s))
    inst.f("FreeFMUstate", byref(s))
    return st


# --------------------------------------------------------------------------------------
# the table


@pytest.mark.parametrize("name", [*FMUS, *(f"native/{m}" for m in FMUS), "Counter"])
def test_every_call_in_every_state(subjects, name):
    if name not in subjects:
        pytest.skip("gcc is not installed: the C fixture model cannot be built")
    subject, failures = subjects[name], []
    inst = subject.instance()
    try:
        for state in STATES:
            for call, allowed in ALLOWED.items():
                if inst.f("Reset") != OK:  # every case from a fresh instance in `state`
                    failures.append(f"{state}: fmi2Reset before {call} failed: {inst.messages()}")
                    continue
                subject.bring(inst, state)
                try:
                    st = _call(subject, inst, call)
                except pytest.skip.Exception:
                    continue
                refused_by_state = f"fmi2{call}: not allowed in state '{state}'" in inst.messages()
                if state in allowed:
                    want = NOT_OK_WHEN_ALLOWED.get(call, OK)
                    sets_parameter = call in FIXED_PARAMETER_SETS or (
                        call == "SetReal" and subject.vars.real_in_is_parameter
                    )
                    if sets_parameter and state == "step mode":
                        want = ERROR  # a fixed parameter after initialisation: the model's refusal
                    if st != want or refused_by_state:
                        failures.append(f"{state}: fmi2{call} allowed, got status {st}: {inst.messages()[-300:]}")
                elif st != ERROR or not refused_by_state:
                    failures.append(f"{state}: fmi2{call} forbidden, got status {st}: {inst.messages()[-300:]}")
    finally:
        inst.free()
    assert not failures, f"{len(failures)} cases:\n" + "\n".join(failures)


@pytest.mark.parametrize("name", ["StagePlant", "native/DMPC", "Counter"])
def test_a_refused_call_leaves_the_error_state_only_by_a_state_or_reset(subjects, name):
    if name not in subjects:
        pytest.skip("gcc is not installed")
    subject = subjects[name]
    inst = subject.instance()
    try:
        subject.bring(inst, "step mode")
        assert inst.f("EnterInitializationMode") == ERROR  # forbidden in step mode → error state
        assert inst.do_step(subject.vars.step_s) == ERROR
        assert "fmi2DoStep: not allowed in state 'error'" in inst.messages()
        assert inst.f("Terminate") == ERROR  # still the error state: no normal end from it
        out = (c_double * 1)()
        assert inst.f("GetReal", (c_uint * 1)(subject.vars.real_out), 1, out) == OK  # the getters, for debugging
        assert inst.set_state_bytes(subject.good_state()) == OK  # a good state recovers it …
        inst.time = subject.vars.step_s  # … at the time it carries
        assert inst.do_step(subject.vars.step_s) == OK, inst.messages()
        assert inst.f("Terminate") == OK  # back in step mode: a normal end
    finally:
        inst.free()


def test_wrong_guid_or_another_fmus_resources_are_refused(subjects):
    plant, dmpc = subjects["StagePlant"], subjects["DMPC"]
    inst = plant.instance()
    try:
        assert inst.instantiate(dmpc.guid) is None
        assert f"GUID given {dmpc.guid}, this binary {plant.guid}" in inst.messages()
        inst.log.clear()
        assert inst.instantiate(plant.guid, dmpc.folder / "resources") is None
        assert "are not this FMU's" in inst.messages() and dmpc.guid in inst.messages()
    finally:
        inst.free()


def test_null_and_foreign_pointers_do_not_crash(subjects):
    lib = subjects["StagePlant"].binary.lib
    assert lib.fmi2DoStep(None, 0.0, 1e-4, 1) == ERROR
    assert lib.fmi2GetReal(None, None, 1, None) == ERROR
    junk = ctypes.create_string_buffer(256)
    assert lib.fmi2Terminate(ctypes.cast(junk, c_void_p)) == ERROR  # not an instance of ours
    lib.fmi2FreeInstance(ctypes.cast(junk, c_void_p))
    lib.fmi2FreeInstance(None)
    inst = subjects["StagePlant"].instance()
    try:
        subjects["StagePlant"].bring(inst, "step mode")
        assert inst.f("GetReal", POINTER(c_uint)(), 1, POINTER(c_double)()) == ERROR
        assert "vr or value is NULL" in inst.messages()
        assert inst.f("SetFMUstate", ctypes.cast(junk, c_void_p)) == ERROR
    finally:
        inst.free()


def test_the_binary_is_built_from_the_glue_and_the_python_hooks():
    names = [p.name for p in fmu_binary.SOURCES]
    assert names == ["s6d_fmi2.c", "s6d_glue.c", "s6d_state.c", "s6d_mem.c", "s6d_pymodel.c"]


# --------------------------------------------------------------------------------------
# fmi2SetupExperiment's arguments

NAN, INF = float("nan"), float("inf")
# (toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime) → the refusal's log line
BAD_EXPERIMENTS = {
    "tolerance nan": ((1, NAN, 0.0, 0, 0.0), "fmi2SetupExperiment: tolerance = nan must be finite and >= 0"),
    "tolerance < 0": ((1, -1e-6, 0.0, 0, 0.0), "fmi2SetupExperiment: tolerance = -1e-06 must be finite and >= 0"),
    "tolerance inf": ((1, INF, 0.0, 0, 0.0), "fmi2SetupExperiment: tolerance = inf must be finite and >= 0"),
    "start nan": ((0, 0.0, NAN, 0, 0.0), "fmi2SetupExperiment: startTime = nan must be finite and >= 0"),
    "start < 0": ((0, 0.0, -1.0, 0, 0.0), "fmi2SetupExperiment: startTime = -1 must be finite and >= 0"),
    "start inf": ((0, 0.0, INF, 0, 0.0), "fmi2SetupExperiment: startTime = inf must be finite and >= 0"),
    "start -inf": ((0, 0.0, -INF, 1, 1.0), "fmi2SetupExperiment: startTime = -inf must be finite and >= 0"),
    "stop < start": ((0, 0.0, 1.0, 1, 0.5), "stopTime = 0.5 must be finite and >= startTime = 1"),
    "stop nan": ((0, 0.0, 0.0, 1, NAN), "stopTime = nan must be finite and >= startTime = 0"),
    "stop inf": ((0, 0.0, 0.0, 1, INF), "stopTime = inf must be finite and >= startTime = 0"),
}
# what the same calls accept: an undefined tolerance or stop time is not looked at; stop = start
GOOD_EXPERIMENTS = {
    "undefined tolerance nan": (0, NAN, 0.0, 0, 0.0),
    "undefined stop nan": (0, 0.0, 0.5, 0, NAN),
    "undefined stop < start": (0, 0.0, 0.5, 0, 0.1),
    "stop = start": (1, 0.0, 0.25, 1, 0.25),
}


@pytest.mark.parametrize("name", [*FMUS, *(f"native/{m}" for m in FMUS), "Counter"])
def test_setup_experiment_refuses_times_and_tolerances_that_are_not_finite_or_ordered(subjects, name):
    """A NaN, ±inf or negative startTime / tolerance, a stopTime below startTime or not finite:
    fmi2Error with a log line naming the argument and its value, and the instance in the
    error state (left by fmi2Reset); what is valid (or not defined) is accepted."""
    if name not in subjects:
        pytest.skip("gcc is not installed: the C fixture model cannot be built")
    inst, failures = subjects[name].instance(), []
    try:
        for label, (args, line) in BAD_EXPERIMENTS.items():
            assert inst.f("Reset") == OK, inst.messages()
            inst.log.clear()
            st = inst.f("SetupExperiment", *args)
            refused = [(s, m) for s, _, m in inst.log if line in m]
            if st != ERROR or not refused or refused[0][0] != ERROR:
                failures.append(f"{label}: status {st}, log {inst.messages()!r}")
            inst.log.clear()
            if inst.f("EnterInitializationMode") != ERROR or "not allowed in state 'error'" not in inst.messages():
                failures.append(f"{label}: not in the error state after the refusal: {inst.messages()!r}")
        for label, args in GOOD_EXPERIMENTS.items():
            assert inst.f("Reset") == OK, inst.messages()
            inst.log.clear()
            st = inst.f("SetupExperiment", *args)
            if st != OK or inst.f("EnterInitializationMode") != OK:
                failures.append(f"{label}: refused: {inst.messages()!r}")
    finally:
        inst.free()
    assert not failures, "\n".join(failures)
