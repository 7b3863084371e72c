"""One FMI 3.0 co-simulation instance with the master's hot path (the FMI 2.0 one's twin).

The master wires scalars (:mod:`harness.fmi3_view`: each array element is a scalar with a
synthetic value reference). :meth:`Fmu3Instance.arrays` turns a list of them into a
plan: the FMI 3.0 value references they live in and one buffer of all their elements,
so one ``fmi3GetFloat64``/``fmi3SetFloat64`` serves the list. When the list is those
variables' elements in order — how our FMUs are wired — the caller's buffer *is* that
buffer (no copy); otherwise the elements are gathered or scattered, and a set keeps the
elements outside the list at their current values (an FMI 3.0 set writes whole arrays).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from ctypes import POINTER, byref, c_bool, c_double, c_int, c_int32, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import Any

from fmpy import platform_tuple
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import ModelDescription

from .errors import FmuCallError
from .fmi3_view import Element, scalar_view
from .fmu_base import CVector, InstanceBase

__all__ = ["Fmu3Instance", "STATUS_NAMES", "TERMINATE"]

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal")
TERMINATE = 100  # not an fmi3Status: a doStep that returned terminateSimulation (c/s6d_cosim.c)
_CTYPES = {"Float64": c_double, "Int32": c_int32, "Boolean": c_bool}
_ELEM = {"Float64": 0, "Int32": 1, "Boolean": 2}  # s6d_cosim_vec's element types


class _Plan:
    """Scalars → the FMI 3.0 value references and the buffer of all their elements."""

    def __init__(self, elements: Sequence[Element], ctype: Any) -> None:
        vrs: list[Element] = []
        for e in elements:
            if all(e.vr != v.vr for v in vrs):
                vrs.append(e)
        offsets, total = {}, 0
        for e in vrs:
            offsets[e.vr] = total
            total += e.size
        self.vrs = (c_uint * len(vrs))(*(e.vr for e in vrs))
        self.n_values = total
        kinds = {e.type for e in elements} or {"Float64"}
        if len(kinds) > 1:
            raise ValueError(f"one plan holds one FMI 3.0 type, got {sorted(kinds)}")
        self.kind = kinds.pop()
        own = _CTYPES[self.kind]
        self.full = (own * total)()
        self.pos = [offsets[e.vr] + e.index for e in elements]
        same_type = own is ctype or {own, ctype} <= {c_int, c_int32}
        self.alias = same_type and self.pos == list(range(total))
        self.filled = False  # a set first reads the elements it does not write

    def __len__(self) -> int:
        return len(self.pos)


class Fmu3Instance(InstanceBase):
    """Extracts, loads and instantiates one FMI 3.0 co-simulation FMU; removes its folder on close."""

    FMI = "fmi3"
    FMI_VERSION = "3.0"
    BINARY_FOLDER = platform_tuple  # binaries/<this>/ holds this platform's binary (x86_64-linux …)
    STATUS_NAMES = STATUS_NAMES
    CALL_NAMES = {"do_step": "fmi3DoStep"}  # the stepping loops' calls by role (sets and gets: by type)

    def __init__(self, name: str, fmu_path: str | Path, model: ModelDescription, log_limit: int = 200) -> None:
        self._start_stop: tuple[float, float | None] = (0.0, None)
        self.elements = scalar_view(model)[1]
        self._open(name, fmu_path, model, log_limit)
        try:
            self._slave = FMU3Slave(
                guid=model.guid, unzipDirectory=self._unzip, modelIdentifier=model.coSimulation.modelIdentifier,
                instanceName=name,
            )  # fmt: skip
            self._guarded("fmi3InstantiateCoSimulation", lambda: self._slave.instantiate(logMessage=self._on_log))
            self._bind(self._slave.dll)
        except BaseException:
            self.close()
            raise

    def _bind(self, dll: ctypes.CDLL) -> None:
        c = self._slave.component
        self._c = c
        values = [c_void_p, POINTER(c_uint), c_size_t]
        self._get = {k: _fn(dll, f"fmi3Get{k}", [*values, POINTER(t), c_size_t]) for k, t in _CTYPES.items()}
        self._set = {k: _fn(dll, f"fmi3Set{k}", [*values, POINTER(t), c_size_t]) for k, t in _CTYPES.items()}
        out = [POINTER(c_bool), POINTER(c_bool), POINTER(c_bool), POINTER(c_double)]
        self._do_step = _fn(dll, "fmi3DoStep", [c_void_p, c_double, c_double, c_bool, *out])
        self._flags = (c_bool(), c_bool(), c_bool(), c_double())
        self._flag_refs = tuple(byref(f) for f in self._flags)

    def _on_log(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        label = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.log.append(f"[{label}] {text}")

    # --- status ------------------------------------------------------------------------
    def failure(self, call: str, st: int) -> FmuCallError:
        """The error of ``call`` returning status code ``st`` (> fmi3Warning, or :data:`TERMINATE`)."""
        if st == TERMINATE:
            return self._fail(call, "terminateSimulation requested")
        return self._fail(call, STATUS_NAMES[st] if st < len(STATUS_NAMES) else st)

    def _check(self, call: str, st: int) -> None:
        if st > 1:
            raise self.failure(call, st)

    # --- set-up ------------------------------------------------------------------------
    def set_value(self, name: str, value: Any) -> None:
        """One scalar by name (a parameter or a start value)."""
        var = self.variables.get(name)
        if var is None:
            raise self._fail(f"set {name}", "unknown variable")
        self.set_values(var.type, [var.valueReference], [value])

    def setup(self, start_s: float, stop_s: float | None) -> None:
        self.time = start_s
        self._start_stop = (start_s, stop_s)

    def enter_initialization(self) -> None:
        start, stop = self._start_stop
        self._guarded("fmi3EnterInitializationMode",
                      lambda: self._slave.enterInitializationMode(startTime=start, stopTime=stop))  # fmt: skip

    def exit_initialization(self) -> None:
        self._guarded("fmi3ExitInitializationMode", self._slave.exitInitializationMode)

    def get_values(self, kind: str, vrs: Sequence[int]) -> list[Any]:
        """Slow path: the scalars' values as Python values."""
        if kind == "String":
            return [self._string(vr) for vr in vrs]
        plan = _Plan([self.elements[vr] for vr in vrs], c_double)
        self._call_get(plan)
        return [plan.full[p] for p in plan.pos]

    def _string(self, key: int) -> str:
        e = self.elements[key]
        return self._guarded("fmi3GetString", lambda: self._slave.getString([e.vr]))[0].decode()

    def set_values(self, kind: str, vrs: Sequence[int], values: Sequence[Any]) -> None:
        if kind == "String":
            for vr, value in zip(vrs, values, strict=True):
                e = self.elements[vr]
                self._guarded("fmi3SetString", lambda e=e, v=value: self._slave.setString([e.vr], [str(v)]))
            return
        plan = _Plan([self.elements[vr] for vr in vrs], c_double)
        self._call_get(plan)  # the elements not written keep their values
        for p, value in zip(plan.pos, values, strict=True):
            plan.full[p] = value
        self._call_set(plan)

    # --- hot path ----------------------------------------------------------------------
    def arrays(self, vrs: Sequence[int], ctype: Any = c_double) -> tuple[_Plan, ctypes.Array]:
        """A plan for the scalars ``vrs`` and the caller's value buffer (the plan's own when they alias)."""
        plan = _Plan([self.elements[vr] for vr in vrs], ctype)
        return plan, plan.full if plan.alias else (ctype * len(vrs))()

    def _call_get(self, plan: _Plan) -> None:
        st = self._get[plan.kind](self._c, plan.vrs, len(plan.vrs), plan.full, plan.n_values)
        if st > 1:
            self._check(f"fmi3Get{plan.kind}", st)

    def _call_set(self, plan: _Plan) -> None:
        st = self._set[plan.kind](self._c, plan.vrs, len(plan.vrs), plan.full, plan.n_values)
        if st > 1:
            self._check(f"fmi3Set{plan.kind}", st)

    def set_real(self, plan: _Plan, values: ctypes.Array) -> None:
        if values is not plan.full:  # the caller's own buffer: gather
            if not plan.filled:
                self._call_get(plan)
                plan.filled = True
            full = plan.full
            for i, p in enumerate(plan.pos):
                full[p] = values[i]
        self._call_set(plan)

    def get_real(self, plan: _Plan, values: ctypes.Array) -> None:
        self._call_get(plan)
        if values is not plan.full:  # the caller's own buffer: scatter
            full = plan.full
            for i, p in enumerate(plan.pos):
                values[i] = full[p]

    def get_int(self, kind: str, plan: _Plan, values: ctypes.Array) -> None:
        """Int32 or Boolean scalars into a c_int array."""
        self.get_real(plan, values)

    def do_step(self, t: float, h: float) -> None:
        """fmi3DoStep from t over h (no early return is asked for); afterwards :attr:`time` is t + h."""
        self.time = t
        st = self._do_step(self._c, t, h, True, *self._flag_refs)
        if st > 1:
            self._check("fmi3DoStep", st)
        if self._flags[1].value:
            raise self.failure("fmi3DoStep", TERMINATE)
        self.time = t + h

    # --- the C loop's view (harness.cosim_c) ----------------------------------------------
    def c_step(self) -> tuple[int, int, int]:
        """(FMI major version, instance, fmi3DoStep's address)."""
        return 3, self._c, ctypes.cast(self._do_step, c_void_p).value

    def c_vector(self, role: str, plan: _Plan, buf: ctypes.Array) -> tuple[CVector, str]:
        """One hot call of the C loop (``role``: set_real, get_real, Integer, Boolean) and its name:
        the call on the plan's whole arrays, ``buf`` gathered or scattered unless it is them."""
        setting = role == "set_real"
        if setting and buf is not plan.full and not plan.filled:  # as set_real's first call does
            self._call_get(plan)
            plan.filled = True
        name = f"fmi3{'Set' if setting else 'Get'}{plan.kind}"
        fn = (self._set if setting else self._get)[plan.kind]
        pos = None if buf is plan.full else (c_size_t * len(plan.pos))(*plan.pos)
        n = len(plan.pos)
        full = ctypes.addressof(plan.full) if plan.n_values else None
        vrs = ctypes.addressof(plan.vrs) if len(plan.vrs) else None
        data = ctypes.addressof(buf) if n else None
        vec = CVector(ctypes.cast(fn, c_void_p).value, vrs, len(plan.vrs), full, plan.n_values, data, pos, n,
                      _ELEM[plan.kind])  # fmt: skip
        return vec, name

    @staticmethod
    def scalars(model: ModelDescription) -> dict[str, Any]:
        """The FMU's variables by name as the master wires them: every array element a scalar."""
        return scalar_view(model)[0]

    def _state_calls(self) -> tuple[Any, Any, Any]:
        s = self._slave
        return s.getFMUState, s.setFMUState, s.freeFMUState

    # --- state and teardown ------------------------------------------------------------
    @property
    def slave(self) -> FMU3Slave:
        return self._slave


def _fn(dll: ctypes.CDLL, name: str, argtypes: list) -> Any:
    f = dll[name]
    f.argtypes = argtypes
    f.restype = c_int
    return f
