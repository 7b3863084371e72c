"""A raw ctypes driver of an FMI 2.0 binary for the conformance tests: every call, its status, the log.

fmpy's ``FMU2Slave`` raises on an error status and has no entry for some calls; the
conformance tests need the status of every call in every state, so this calls the
binary's functions as an importer would, with valid arguments, and records what the
logger received.
"""

from __future__ import annotations

import ctypes
import zipfile
from ctypes import POINTER, byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi2 import (
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
)

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
_libc = ctypes.CDLL(None)
_libc.calloc.restype = c_void_p
_libc.calloc.argtypes = [c_size_t, c_size_t]
_libc.free.argtypes = [c_void_p]

_SIGNATURES: dict[str, list] = {
    "fmi2Instantiate": [c_char_p, c_int, c_char_p, c_char_p, POINTER(fmi2CallbackFunctions), c_int, c_int],
    "fmi2FreeInstance": [c_void_p],
    "fmi2SetDebugLogging": [c_void_p, c_int, c_size_t, POINTER(c_char_p)],
    "fmi2SetupExperiment": [c_void_p, c_int, c_double, c_double, c_int, c_double],
    "fmi2EnterInitializationMode": [c_void_p],
    "fmi2ExitInitializationMode": [c_void_p],
    "fmi2Terminate": [c_void_p],
    "fmi2Reset": [c_void_p],
    "fmi2GetReal": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)],
    "fmi2SetReal": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)],
    "fmi2GetInteger": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)],
    "fmi2SetInteger": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)],
    "fmi2GetBoolean": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)],
    "fmi2SetBoolean": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)],
    "fmi2GetString": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_char_p)],
    "fmi2SetString": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_char_p)],
    "fmi2GetFMUstate": [c_void_p, POINTER(c_void_p)],
    "fmi2SetFMUstate": [c_void_p, c_void_p],
    "fmi2FreeFMUstate": [c_void_p, POINTER(c_void_p)],
    "fmi2SerializedFMUstateSize": [c_void_p, c_void_p, POINTER(c_size_t)],
    "fmi2SerializeFMUstate": [c_void_p, c_void_p, c_char_p, c_size_t],
    "fmi2DeSerializeFMUstate": [c_void_p, c_char_p, c_size_t, POINTER(c_void_p)],
    "fmi2DoStep": [c_void_p, c_double, c_double, c_int],
    "fmi2CancelStep": [c_void_p],
    "fmi2GetStatus": [c_void_p, c_int, POINTER(c_int)],
    "fmi2GetRealStatus": [c_void_p, c_int, POINTER(c_double)],
    "fmi2GetIntegerStatus": [c_void_p, c_int, POINTER(c_int)],
    "fmi2GetBooleanStatus": [c_void_p, c_int, POINTER(c_int)],
    "fmi2GetStringStatus": [c_void_p, c_int, POINTER(c_char_p)],
    "fmi2GetDirectionalDerivative": [
        c_void_p,
        POINTER(c_uint),
        c_size_t,
        POINTER(c_uint),
        c_size_t,
        POINTER(c_double),
        POINTER(c_double),
    ],
    "fmi2SetRealInputDerivatives": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int), POINTER(c_double)],
    "fmi2GetRealOutputDerivatives": [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int), POINTER(c_double)],
}


def unpack(fmu: Path, dest: Path) -> Path:
    """Extract ``fmu`` into ``dest`` (returns it)."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


class Binary:
    """The FMI 2.0 functions of one shared object, typed."""

    def __init__(self, so: Path) -> None:
        self.lib = ctypes.CDLL(str(so))
        for name, args in _SIGNATURES.items():
            fn = getattr(self.lib, name)
            fn.argtypes = args
            fn.restype = c_void_p if name == "fmi2Instantiate" else (None if name == "fmi2FreeInstance" else c_int)


@dataclass
class Variables:
    """Value references to call with valid arguments (from the model description)."""

    real_in: int
    real_out: int
    integer: int | None
    boolean: int | None
    string: int | None
    step_s: float
    real_in_is_parameter: bool = False  # an FMU without Real inputs (the Trajectory): a parameter is set
    integer_start: int = 1  # a value the Integer parameter takes (its start: it may be pinned, min = max)


def variables_of(folder: Path) -> Variables:
    md = read_model_description(str(folder / "modelDescription.xml"))
    first = {(v.type, v.causality): v for v in reversed(md.modelVariables)}
    by = {key: v.valueReference for key, v in first.items()}
    ts = next((float(v.start) for v in md.modelVariables if v.name == "sample_time"), 1e-4)
    has_input = ("Real", "input") in by
    return Variables(
        real_in=by[("Real", "input")] if has_input else by[("Real", "parameter")],
        real_out=by[("Real", "output")],
        integer=by.get(("Integer", "parameter")),
        boolean=by.get(("Boolean", "parameter")),
        string=by.get(("String", "parameter")),
        step_s=ts,
        real_in_is_parameter=not has_input,
        integer_start=int(first[("Integer", "parameter")].start or 0) if ("Integer", "parameter") in first else 1,
    )


@dataclass
class Instance:
    """One instance, driven call by call; ``log`` holds (status, category, message)."""

    binary: Binary
    guid: str
    folder: Path
    name: str = "inst"
    log: list[tuple[int, str, str]] = field(default_factory=list)
    time: float = 0.0

    def __post_init__(self) -> None:
        def logger(env, inst, status, category, message):
            self.log.append((status, (category or b"").decode(), (message or b"").decode(errors="replace")))

        self._cb = fmi2CallbackFunctions(
            logger=fmi2CallbackLoggerTYPE(logger),
            allocateMemory=fmi2CallbackAllocateMemoryTYPE(_libc.calloc),
            freeMemory=fmi2CallbackFreeMemoryTYPE(_libc.free),
            stepFinished=fmi2StepFinishedTYPE(),
            componentEnvironment=None,
        )
        self.c = self.instantiate(self.guid)

    def instantiate(self, guid: str, resources: Path | None = None) -> int | None:
        uri = (resources or self.folder / "resources").resolve().as_uri()
        return self.binary.lib.fmi2Instantiate(
            self.name.encode(), 1, guid.encode(), uri.encode(), byref(self._cb), 0, 0
        )

    def f(self, name: str, *args) -> int:
        return getattr(self.binary.lib, f"fmi2{name}")(self.c, *args)

    def messages(self) -> str:
        return "\n".join(m for _, _, m in self.log)

    # the lifecycle, with valid arguments
    def setup(self) -> int:
        self.time = 0.0
        return self.f("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)

    def to_step_mode(self) -> None:
        for st in (self.setup(), self.f("EnterInitializationMode"), self.f("ExitInitializationMode")):
            assert st == OK, self.messages()

    def do_step(self, h: float) -> int:
        st = self.f("DoStep", self.time, h, 1)
        if st == OK:
            self.time += h
        return st

    def get_state_bytes(self) -> bytes:
        s = c_void_p()
        assert self.f("GetFMUstate", byref(s)) == OK, self.messages()
        n = c_size_t()
        assert self.f("SerializedFMUstateSize", s, byref(n)) == OK
        buf = ctypes.create_string_buffer(n.value)
        assert self.f("SerializeFMUstate", s, buf, n) == OK
        assert self.f("FreeFMUstate", byref(s)) == OK
        return buf.raw

    def set_state_bytes(self, data: bytes) -> int:
        """DeSerialize + SetFMUstate; returns the first non-OK status (or OK)."""
        s = c_void_p()
        st = self.f("DeSerializeFMUstate", data, len(data), byref(s))
        if st != OK:
            return st
        st = self.f("SetFMUstate", s)
        self.f("FreeFMUstate", byref(s))
        return st

    def free(self) -> None:
        if self.c:
            self.binary.lib.fmi2FreeInstance(self.c)
            self.c = None
