"""One FMU instance on fmpy's low-level FMI 2.0 API, with a preallocated ctypes hot path.

fmpy's list-based methods cost ~1.7 µs per call more than raw ctypes with arrays built
once (docs/toolchain.md); the master's loop calls :meth:`set_real`, :meth:`do_step`,
:meth:`get_real` and :meth:`get_int`, which use the arrays below and check every status.
Log messages from the FMU are kept (the last ``log_limit``) to explain a failure.
"""

from __future__ import annotations

import ctypes
import itertools
from collections import deque
from collections.abc import Sequence
from ctypes import byref, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import Any

from fmpy import calloc, free, platform
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import ModelDescription

from .errors import FmuCallError
from .fmu_base import CVector, InstanceBase

__all__ = ["Fmu2Instance", "FmuInstance", "STATUS_NAMES", "HOT_CALLS", "CALL_NAMES"]

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")
# The calls of the master's stepping loop, also as ctypes function objects without argtypes
# (:attr:`FmuInstance.raw`): called with prebuilt ctypes arguments they cost ~0.4 µs instead
# of ~0.9 µs with argtypes conversion; their addresses serve the C loop (harness.cosim_c).
HOT_CALLS = (
    "fmi2SetReal", "fmi2GetReal", "fmi2SetInteger", "fmi2GetInteger", "fmi2SetBoolean", "fmi2GetBoolean",
    "fmi2DoStep",
)  # fmt: skip
# the calls of the stepping loops by role (harness.stepping, harness.cosim_c)
CALL_NAMES = {
    "set_real": "fmi2SetReal", "do_step": "fmi2DoStep", "get_real": "fmi2GetReal",
    "Integer": "fmi2GetInteger", "Boolean": "fmi2GetBoolean",
}  # fmt: skip


class Fmu2Instance(InstanceBase):
    """Extracts, loads and instantiates one FMI 2.0 co-simulation FMU; removes its folder on close."""

    FMI = "fmi2"
    FMI_VERSION = "2.0"
    BINARY_FOLDER = platform  # binaries/<this>/ holds this platform's binary (linux64 …)
    STATUS_NAMES = STATUS_NAMES
    CALL_NAMES = CALL_NAMES

    def __init__(self, name: str, fmu_path: str | Path, model: ModelDescription, log_limit: int = 200) -> None:
        self._log_key = 0
        self._open(name, fmu_path, model, log_limit)
        try:
            self._slave = self._load(model)
            self._callbacks = _callbacks_for(self)
            self._guarded("fmi2Instantiate", lambda: self._slave.instantiate(callbacks=self._callbacks, loggingOn=True))
            dll = self._slave.dll
            self.handle = c_void_p(self._slave.component)  # the component, as the raw calls take it
            self.raw = {name: _raw(dll, name) for name in HOT_CALLS}
            self._t, self._h = c_double(), c_double()  # doStep's arguments, reused
            self._sizes: dict[int, c_size_t] = {}  # the counts the raw calls take, one object per count
        except BaseException:
            self.close()
            raise

    def _load(self, model: ModelDescription) -> FMU2Slave:
        """fmpy's slave: loads the platform binary (a failure names the FMU and the reason)."""
        try:
            return FMU2Slave(
                guid=model.guid,
                unzipDirectory=self._unzip,
                modelIdentifier=model.coSimulation.modelIdentifier,
                instanceName=self.name,
            )
        except Exception as exc:  # fmpy raises a plain Exception for a missing or unloadable library
            self.log.append(f"[error] {' '.join(str(exc).split())}")
            raise self._fail("loading the binary", "failed") from exc

    # --- logging and status ----------------------------------------------------------
    def failure(self, call: str, st: int) -> FmuCallError:
        """The error of ``call`` returning status code ``st`` (> fmi2Warning) at :attr:`time`."""
        return self._fail(call, STATUS_NAMES[st] if st < 6 else st)

    def address(self, name: str) -> int:
        """The address of one of :data:`HOT_CALLS` in the FMU's binary (for the C loop)."""
        return ctypes.cast(self.raw[name], c_void_p).value

    # --- the C loop's view (harness.cosim_c) ----------------------------------------------
    def c_step(self) -> tuple[int, int, int]:
        """(FMI major version, component, fmi2DoStep's address)."""
        return 2, self.handle.value, self.address("fmi2DoStep")

    def c_vector(self, role: str, ref: ctypes.Array, buf: ctypes.Array) -> tuple[CVector, str]:
        """One hot call of the C loop on ``buf`` (``role``: set_real, get_real, Integer, Boolean)
        and the call's name: FMI 2.0 calls take the caller's buffer itself."""
        name = CALL_NAMES[role]
        n = len(ref)
        data = ctypes.addressof(buf) if n else None
        vr = ctypes.addressof(ref) if n else None
        elem = 0 if role in ("set_real", "get_real") else 1
        return CVector(self.address(name), vr, n, data, n, data, None, n, elem), name

    # --- set-up ------------------------------------------------------------------------
    def set_value(self, name: str, value: Any) -> None:
        """Set one variable by name through fmpy (parameters and start values)."""
        var = self.variables.get(name)
        if var is None:
            raise self._fail(f"set {name}", "unknown variable")
        vr = [var.valueReference]
        kind = var.type
        if kind == "Real":
            self._guarded(f"fmi2SetReal({name})", lambda: self._slave.setReal(vr, [float(value)]))
        elif kind in ("Integer", "Enumeration"):
            self._guarded(f"fmi2SetInteger({name})", lambda: self._slave.setInteger(vr, [int(value)]))
        elif kind == "Boolean":
            self._guarded(f"fmi2SetBoolean({name})", lambda: self._slave.setBoolean(vr, [bool(value)]))
        else:
            self._guarded(f"fmi2SetString({name})", lambda: self._slave.setString(vr, [str(value)]))

    def setup(self, start_s: float, stop_s: float | None) -> None:
        self.time = start_s
        self._guarded("fmi2SetupExperiment", lambda: self._slave.setupExperiment(startTime=start_s, stopTime=stop_s))

    def enter_initialization(self) -> None:
        self._guarded("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization(self) -> None:
        self._guarded("fmi2ExitInitializationMode", self._slave.exitInitializationMode)

    def get_values(self, kind: str, vrs: Sequence[int]) -> list[Any]:
        """Slow path (fmpy lists) for Integer/Boolean/String values."""
        fn = {
            "Integer": self._slave.getInteger,
            "Enumeration": self._slave.getInteger,
            "Boolean": self._slave.getBoolean,
            "String": self._slave.getString,
            "Real": self._slave.getReal,
        }[kind]
        return self._guarded(f"fmi2Get{kind}", lambda: fn(list(vrs)))

    def set_values(self, kind: str, vrs: Sequence[int], values: Sequence[Any]) -> None:
        fn = {
            "Integer": self._slave.setInteger,
            "Enumeration": self._slave.setInteger,
            "Boolean": self._slave.setBoolean,
            "String": self._slave.setString,
            "Real": self._slave.setReal,
        }[kind]
        self._guarded(f"fmi2Set{kind}", lambda: fn(list(vrs), list(values)))

    # --- hot path ------------------------------------------------------------------------
    @staticmethod
    def arrays(vrs: Sequence[int], ctype: Any = c_double) -> tuple[ctypes.Array, ctypes.Array]:
        """A value-reference array and a value buffer (c_double, or c_int) for the hot path."""
        return (c_uint * len(vrs))(*vrs), (ctype * len(vrs))()

    # The calls below are the raw function objects of HOT_CALLS on prebuilt ctypes arguments
    # (~0.4 µs a call instead of ~0.9 µs through argtypes): the Python loop's hot path.
    def _size(self, n: int) -> c_size_t:
        size = self._sizes.get(n)
        if size is None:
            size = self._sizes[n] = c_size_t(n)
        return size

    def _vector(self, call: str, vr_array: ctypes.Array, values: ctypes.Array) -> None:
        st = self.raw[call](self.handle, vr_array, self._size(len(vr_array)), values)
        if st > 1:
            raise self.failure(call, st)

    def set_real(self, vr_array: ctypes.Array, values: ctypes.Array) -> None:
        self._vector("fmi2SetReal", vr_array, values)

    def get_real(self, vr_array: ctypes.Array, values: ctypes.Array) -> None:
        self._vector("fmi2GetReal", vr_array, values)

    def get_int(self, kind: str, vr_array: ctypes.Array, values: ctypes.Array) -> None:
        """fmi2GetInteger (Integer, Enumeration) or fmi2GetBoolean into a c_int array."""
        self._vector("fmi2GetBoolean" if kind == "Boolean" else "fmi2GetInteger", vr_array, values)

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep from t over h; afterwards :attr:`time` is t + h (a later failure names that time)."""
        self.time = t
        self._t.value = t
        self._h.value = h
        st = self.raw["fmi2DoStep"](self.handle, self._t, self._h, 1)
        if st > 1:
            raise self.failure("fmi2DoStep", st)
        self.time = t + h

    # --- state and teardown --------------------------------------------------------------
    @property
    def slave(self) -> FMU2Slave:
        """fmpy's object, for what the hot path does not cover (FMU state, reset)."""
        return self._slave

    def _forget_log(self) -> None:
        _LOGS.pop(self._log_key, None)

    def _state_calls(self) -> tuple[Any, Any, Any]:
        s = self._slave
        return s.getFMUstate, s.setFMUstate, s.freeFMUstate

    @staticmethod
    def scalars(model: ModelDescription) -> dict[str, Any]:
        """The FMU's variables by name, as the master wires them (FMI 2.0: as declared)."""
        return {v.name: v for v in model.modelVariables}


FmuInstance = Fmu2Instance  # the name before FMI 3.0 had its twin


# fmpy's logger proxy (which formats the FMU's printf-style message) keeps ONE Python
# logger for the whole process: every instance uses this one, kept alive for the life of
# the process, which dispatches on the componentEnvironment key to the instance's log.
_LOGS: dict[int, deque[str]] = {}
_next_key = itertools.count(1)


def _dispatch(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    log = _LOGS.get(env or 0)
    if log is None:
        return
    label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
    text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
    log.append(f"[{label}] {text}")


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)


def _callbacks_for(inst: Fmu2Instance) -> fmi2CallbackFunctions:
    inst._log_key = next(_next_key)
    _LOGS[inst._log_key] = inst.log
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER
    cb.allocateMemory = _ALLOCATE
    cb.freeMemory = _FREE
    cb.componentEnvironment = inst._log_key
    try:
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(cb))
    except Exception:  # without the proxy, messages arrive unformatted
        pass
    return cb


def _raw(dll: ctypes.CDLL, name: str) -> Any:
    """A function object of its own (no argtypes: the caller passes ctypes objects), returning fmi2Status."""
    f = dll._FuncPtr((name, dll))
    f.restype = c_int
    return f
