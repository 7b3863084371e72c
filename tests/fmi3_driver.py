"""A raw ctypes driver of an FMI 3.0 binary for the FMI 3.0 tests: every call, its status, the log.

The FMI 3.0 twin of :mod:`tests.fmi2_driver`: fmpy's ``FMU3Slave`` raises on an error
status and has no entry for some calls; the state-machine tests need the status of every
call in every state, so this calls the binary's functions as an importer would, with valid
arguments, and records what ``logMessage`` received.

``python -m tests.fmi3_driver FOLDER MODEL STATE INPUTS K0 OUT`` (a fresh process) loads
the unpacked FMU in FOLDER, brings an instance to Step Mode, sets the serialised state in
the file STATE, steps the rows of INPUTS (``.npy``: the values of the Float64 input array
per step) from step K0 on and saves the Float64 outputs to OUT (``.npy``).
"""

from __future__ import annotations

import ctypes
import sys
from ctypes import POINTER, byref, c_bool, c_char_p, c_double, c_int, c_int32, c_size_t, c_uint32, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi3 import fmi3IntermediateUpdateCallback, fmi3LogMessageCallback

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
VR = POINTER(c_uint32)
F64 = POINTER(c_double)
_I, _P = c_void_p, POINTER  # instance, pointer

_SIGNATURES: dict[str, list] = {
    "fmi3InstantiateCoSimulation": [
        c_char_p,
        c_char_p,
        c_char_p,
        c_bool,
        c_bool,
        c_bool,
        c_bool,
        VR,
        c_size_t,
        c_void_p,
        fmi3LogMessageCallback,
        fmi3IntermediateUpdateCallback,
    ],
    "fmi3InstantiateModelExchange": [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p, fmi3LogMessageCallback],
    "fmi3InstantiateScheduledExecution": [
        c_char_p,
        c_char_p,
        c_char_p,
        c_bool,
        c_bool,
        c_void_p,
        fmi3LogMessageCallback,
        c_void_p,
        c_void_p,
        c_void_p,
    ],
    "fmi3FreeInstance": [_I],
    "fmi3SetDebugLogging": [_I, c_bool, c_size_t, POINTER(c_char_p)],
    "fmi3EnterInitializationMode": [_I, c_bool, c_double, c_double, c_bool, c_double],
    "fmi3ExitInitializationMode": [_I],
    "fmi3EnterEventMode": [_I],
    "fmi3Terminate": [_I],
    "fmi3Reset": [_I],
    "fmi3GetFloat64": [_I, VR, c_size_t, F64, c_size_t],
    "fmi3SetFloat64": [_I, VR, c_size_t, F64, c_size_t],
    "fmi3GetInt32": [_I, VR, c_size_t, POINTER(c_int32), c_size_t],
    "fmi3SetInt32": [_I, VR, c_size_t, POINTER(c_int32), c_size_t],
    "fmi3GetBoolean": [_I, VR, c_size_t, POINTER(c_bool), c_size_t],
    "fmi3SetBoolean": [_I, VR, c_size_t, POINTER(c_bool), c_size_t],
    "fmi3GetString": [_I, VR, c_size_t, POINTER(c_char_p), c_size_t],
    "fmi3SetString": [_I, VR, c_size_t, POINTER(c_char_p), c_size_t],
    "fmi3GetBinary": [_I, VR, c_size_t, POINTER(c_size_t), POINTER(c_void_p), c_size_t],
    "fmi3SetBinary": [_I, VR, c_size_t, POINTER(c_size_t), POINTER(c_void_p), c_size_t],
    "fmi3GetClock": [_I, VR, c_size_t, POINTER(c_bool)],
    "fmi3SetClock": [_I, VR, c_size_t, POINTER(c_bool)],
    "fmi3GetNumberOfVariableDependencies": [_I, c_uint32, POINTER(c_size_t)],
    "fmi3GetVariableDependencies": [_I, c_uint32, POINTER(c_size_t), VR, POINTER(c_size_t), POINTER(c_int), c_size_t],
    "fmi3GetFMUState": [_I, POINTER(c_void_p)],
    "fmi3SetFMUState": [_I, c_void_p],
    "fmi3FreeFMUState": [_I, POINTER(c_void_p)],
    "fmi3SerializedFMUStateSize": [_I, c_void_p, POINTER(c_size_t)],
    "fmi3SerializeFMUState": [_I, c_void_p, c_char_p, c_size_t],
    "fmi3DeserializeFMUState": [_I, c_char_p, c_size_t, POINTER(c_void_p)],
    "fmi3GetDirectionalDerivative": [_I, VR, c_size_t, VR, c_size_t, F64, c_size_t, F64, c_size_t],
    "fmi3GetAdjointDerivative": [_I, VR, c_size_t, VR, c_size_t, F64, c_size_t, F64, c_size_t],
    "fmi3EnterConfigurationMode": [_I],
    "fmi3ExitConfigurationMode": [_I],
    "fmi3GetIntervalDecimal": [_I, VR, c_size_t, F64, POINTER(c_int)],
    "fmi3GetIntervalFraction": [_I, VR, c_size_t, POINTER(ctypes.c_uint64), POINTER(ctypes.c_uint64), POINTER(c_int)],
    "fmi3GetShiftDecimal": [_I, VR, c_size_t, F64],
    "fmi3GetShiftFraction": [_I, VR, c_size_t, POINTER(ctypes.c_uint64), POINTER(ctypes.c_uint64)],
    "fmi3SetIntervalDecimal": [_I, VR, c_size_t, F64],
    "fmi3SetIntervalFraction": [_I, VR, c_size_t, POINTER(ctypes.c_uint64), POINTER(ctypes.c_uint64)],
    "fmi3SetShiftDecimal": [_I, VR, c_size_t, F64],
    "fmi3SetShiftFraction": [_I, VR, c_size_t, POINTER(ctypes.c_uint64), POINTER(ctypes.c_uint64)],
    "fmi3EvaluateDiscreteStates": [_I],
    "fmi3UpdateDiscreteStates": [_I, *[POINTER(c_bool)] * 5, F64],
    "fmi3EnterContinuousTimeMode": [_I],
    "fmi3CompletedIntegratorStep": [_I, c_bool, POINTER(c_bool), POINTER(c_bool)],
    "fmi3SetTime": [_I, c_double],
    "fmi3SetContinuousStates": [_I, F64, c_size_t],
    "fmi3GetContinuousStateDerivatives": [_I, F64, c_size_t],
    "fmi3GetEventIndicators": [_I, F64, c_size_t],
    "fmi3GetContinuousStates": [_I, F64, c_size_t],
    "fmi3GetNominalsOfContinuousStates": [_I, F64, c_size_t],
    "fmi3GetNumberOfEventIndicators": [_I, POINTER(c_size_t)],
    "fmi3GetNumberOfContinuousStates": [_I, POINTER(c_size_t)],
    "fmi3EnterStepMode": [_I],
    "fmi3GetOutputDerivatives": [_I, VR, c_size_t, POINTER(c_int32), F64, c_size_t],
    "fmi3DoStep": [_I, c_double, c_double, c_bool, POINTER(c_bool), POINTER(c_bool), POINTER(c_bool), F64],
    "fmi3ActivateModelPartition": [_I, c_uint32, c_double],
}
_SIGNATURES.update(
    {  # the types no variable of ours has (called with an empty list)
        f"fmi3{gs}{t}": [_I, VR, c_size_t, c_void_p, c_size_t]
        for gs in ("Get", "Set")
        for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64")
    }
)
_INSTANTIATE = ("fmi3InstantiateCoSimulation", "fmi3InstantiateModelExchange", "fmi3InstantiateScheduledExecution")


def vrs(*values: int) -> ctypes.Array:
    return (c_uint32 * len(values))(*values)


def doubles(values) -> ctypes.Array:
    values = list(values)
    return (c_double * len(values))(*values)


class Binary:
    """The FMI 3.0 functions of one shared object, typed."""

    def __init__(self, so: Path) -> None:
        self.lib = ctypes.CDLL(str(so))
        self.lib.fmi3GetVersion.restype = c_char_p
        for name, args in _SIGNATURES.items():
            fn = getattr(self.lib, name)
            fn.argtypes = args
            fn.restype = c_void_p if name in _INSTANTIATE else (None if name == "fmi3FreeInstance" else c_int)


@dataclass
class Variables:
    """Value references and sizes to call with valid arguments (from the model description)."""

    by_name: dict[str, int]
    sizes: dict[int, int]
    real_in: int  # the Float64 input array, or a Float64 parameter for an FMU without inputs
    real_out: int  # the first Float64 output
    int32: int | None
    boolean: int | None
    string: int | None
    step_s: float
    real_in_is_parameter: bool


def variables_of(folder: Path) -> Variables:
    md = read_model_description(str(folder / "modelDescription.xml"))
    by = {(v.type, v.causality): v.valueReference for v in reversed(md.modelVariables)}
    sizes = {v.valueReference: int(np.prod([int(d.start) for d in v.dimensions])) for v in md.modelVariables}
    ts = next((float(v.start) for v in md.modelVariables if v.name == "sample_time"), 1e-4)
    has_input = ("Float64", "input") in by
    return Variables(
        {v.name: v.valueReference for v in md.modelVariables},
        sizes,
        by[("Float64", "input")] if has_input else by[("Float64", "parameter")],
        by[("Float64", "output")],
        by.get(("Int32", "parameter")),
        by.get(("Boolean", "parameter")),
        by.get(("String", "parameter")),
        ts,
        not has_input,
    )


@dataclass
class Instance:
    """One FMI 3.0 co-simulation instance, driven call by call; ``log`` holds (status, category, message)."""

    binary: Binary
    token: str
    folder: Path
    name: str = "inst"
    log: list[tuple[int, str, str]] = field(default_factory=list)
    time: float = 0.0

    def __post_init__(self) -> None:
        def log_message(env, status, category, message):
            self.log.append((status, (category or b"").decode(), (message or b"").decode(errors="replace")))

        self._logger = fmi3LogMessageCallback(log_message)
        self.c = self.instantiate(self.token)

    def resource_path(self, resources: Path | None = None) -> bytes:
        return (str((resources or self.folder / "resources").resolve()) + "/").encode()

    def instantiate(
        self, token: str, resources: Path | None = None, event_mode: bool = False, required: tuple[int, ...] = ()
    ) -> int | None:
        return self.binary.lib.fmi3InstantiateCoSimulation(
            self.name.encode(),
            token.encode(),
            self.resource_path(resources),
            False,
            False,
            event_mode,
            False,
            vrs(*required) if required else None,
            len(required),
            None,
            self._logger,
            fmi3IntermediateUpdateCallback(),
        )

    def f(self, name: str, *args) -> int:
        return getattr(self.binary.lib, f"fmi3{name}")(self.c, *args)

    def messages(self) -> str:
        return "\n".join(m for _, _, m in self.log)

    # the lifecycle, with valid arguments
    def enter_init(self, start: float = 0.0, stop: float | None = None) -> int:
        self.time = start
        return self.f("EnterInitializationMode", False, 0.0, start, stop is not None, stop or 0.0)

    def to_step_mode(self) -> None:
        for st in (self.enter_init(), self.f("ExitInitializationMode")):
            assert st == OK, self.messages()

    def do_step(self, h: float) -> tuple[int, tuple[bool, bool, bool, float]]:
        """fmi3DoStep(time, h): its status and its output arguments (eventHandlingNeeded,
        terminateSimulation, earlyReturn, lastSuccessfulTime)."""
        flags = [c_bool(True), c_bool(True), c_bool(True)]
        reached = c_double(-1.0)
        st = self.f("DoStep", self.time, h, True, *(byref(x) for x in flags), byref(reached))
        if st == OK:
            self.time += h
        return st, (flags[0].value, flags[1].value, flags[2].value, reached.value)

    def get_f64(self, refs: list[int], n: int) -> list[float]:
        out = (c_double * n)()
        assert self.f("GetFloat64", vrs(*refs), len(refs), out, n) == OK, self.messages()
        return list(out)

    def set_f64(self, refs: list[int], values) -> int:
        values = doubles(values)
        return self.f("SetFloat64", vrs(*refs), len(refs), values, len(values))

    def get_state_bytes(self) -> bytes:
        s = c_void_p()
        assert self.f("GetFMUState", byref(s)) == OK, self.messages()
        n = c_size_t()
        assert self.f("SerializedFMUStateSize", s, byref(n)) == OK
        buf = ctypes.create_string_buffer(n.value)
        assert self.f("SerializeFMUState", s, buf, n) == OK
        assert self.f("FreeFMUState", byref(s)) == OK
        return buf.raw

    def set_state_bytes(self, data: bytes) -> int:
        """Deserialize + SetFMUState; returns the first non-OK status (or OK)."""
        s = c_void_p()
        st = self.f("DeserializeFMUState", data, len(data), byref(s))
        if st != OK:
            return st
        st = self.f("SetFMUState", s)
        self.f("FreeFMUState", byref(s))
        return st

    def free(self) -> None:
        if self.c:
            self.binary.lib.fmi3FreeInstance(self.c)
            self.c = None


def outputs(folder: Path) -> tuple[list[int], int]:
    """The Float64 outputs' value references and their number of values."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    outs = [v for v in md.modelVariables if v.type == "Float64" and v.causality == "output"]
    return [v.valueReference for v in outs], sum(int(np.prod([int(d.start) for d in v.dimensions])) for v in outs)


def step_rows(inst: Instance, vars_: Variables, inputs: np.ndarray, k0: int) -> np.ndarray:
    """Steps ``inputs[k0:]`` from the instance's current state (time k·h); one row of outputs per step."""
    outs, n = outputs(inst.folder)
    rows = []
    for k in range(k0, len(inputs)):
        if inputs.shape[1]:
            assert inst.set_f64([vars_.real_in], inputs[k]) == OK, inst.messages()
        inst.time = k * vars_.step_s
        st, flags = inst.do_step(vars_.step_s)
        assert st == OK, inst.messages()
        rows.append(inst.get_f64(outs, n))
    return np.array(rows)


def run_from_state(folder: Path, model: str, state: bytes, inputs: np.ndarray, k0: int) -> np.ndarray:
    md = read_model_description(str(folder / "modelDescription.xml"))
    inst = Instance(Binary(folder / "binaries" / "x86_64-linux" / f"{model}.so"), md.guid, folder)
    try:
        inst.to_step_mode()
        assert inst.set_state_bytes(state) == OK, inst.messages()
        return step_rows(inst, variables_of(folder), inputs, k0)
    finally:
        inst.free()


def main(argv: list[str]) -> int:
    folder, model, state, inputs, k0, out = argv
    np.save(out, run_from_state(Path(folder), model, Path(state).read_bytes(), np.load(inputs), int(k0)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
