"""What the native runner is told: its plan file, from the same set-up as the Python bridge.

:class:`FmuView` is an FMU's variables as the bridge sees them (FMI 2.0 scalars; an FMI 3.0
FMU through :func:`~harness.fmi3_view.scalar_view`, so its arrays ``V[6]``, ``pose_meas[6]``
read as ``V_1 …``, ``x_meas …``), each scalar with the value reference and element the runner
sets or gets. :func:`write_plan` writes one ``key values…`` line per entry (text values in hex,
so no path or string needs quoting; the C reader is ``harness/hil/c/s6d_plan.c``).

Parameters and safe-state limits are decided here without loading the FMU: the values the
instance would hold after initialisation are the model description's start values or what
``--set`` gave (:class:`StartValues` answers :func:`~harness.hil.limits.safe_limits` like an
instance would).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...plant_model.conventions import POSE_REF
from ..errors import HarnessError
from ..fmi3_view import scalar_view

__all__ = ["FmuView", "IoBlock", "StartValues", "io_block", "param_entries", "write_plan"]

FMI2_TYPES = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b", "String": "s"}
FMI3_TYPES = {"Float64": "r", "Int32": "i", "Boolean": "b", "String": "s"}


@dataclass
class FmuView:
    """An FMU's model description with its variables as scalars (``model``) and where each lives."""

    model: Any
    fmi_version: int
    element: dict[str, tuple[int, int, int, str]]  # name → (value reference, element, size, FMI type)

    @classmethod
    def of(cls, md: Any) -> FmuView:
        md = getattr(md, "described", md)  # the description itself, not a scalar view of it
        if str(md.fmiVersion).startswith("3"):
            scalars, elements = scalar_view(md)
            view = copy.copy(md)
            view.modelVariables = list(scalars.values())
            el = {}
            for n, v in scalars.items():
                e = elements[v.valueReference]
                el[n] = (e.vr, e.index, e.size, e.type)
            return cls(view, 3, el)
        el = {v.name: (v.valueReference, 0, 1, v.type) for v in md.modelVariables}
        return cls(md, 2, el)

    def var(self, name: str) -> Any:
        return next(v for v in self.model.modelVariables if v.name == name)


@dataclass
class IoBlock:
    """One set/get call of the runner: value references, the values' start, signal i's index."""

    vrs: list[int]
    init: list[float]
    index: list[int]
    names: list[str]


def io_block(view: FmuView, names: tuple[str, ...] | list[str]) -> IoBlock:
    """The value references (FMI 3.0: whole arrays) that carry ``names``, and each name's position."""
    vrs: list[int] = []
    offset: dict[int, int] = {}
    init: list[float] = []
    for n in names:
        vr, _, size, _ = view.element[n]
        if vr not in offset:
            offset[vr] = len(init)
            vrs.append(vr)
            init.extend([0.0] * size)
    for n, (vr, i, _, _) in view.element.items():  # every element's start, also those not in the list
        if vr in offset:
            start = view.var(n).start
            init[offset[vr] + i] = float(start) if start not in (None, "") else 0.0
    index = [offset[view.element[n][0]] + view.element[n][1] for n in names]
    return IoBlock(vrs, init, index, list(names))


class StartValues:
    """What an initialised instance would hold: start values, overridden by the applied parameters."""

    def __init__(self, view: FmuView) -> None:
        self.view = view
        self.applied: dict[str, Any] = {}
        self._by_vr = {v.valueReference: v for v in view.model.modelVariables}

    def set_value(self, name: str, value: Any) -> None:
        self.applied[name] = value

    def get_values(self, kind: str, vrs: list[int]) -> list[Any]:
        out = []
        for vr in vrs:
            v = self._by_vr[vr]
            value = self.applied.get(v.name, v.start)
            out.append(float(value) if kind == "Real" else ("" if value is None else value))
        return out


def _text(value: Any, code: str) -> str:
    if code == "r":
        return repr(float(value))
    if code == "i":
        return str(int(value))
    if code == "b":
        return "1" if value in (True, "true", "1", 1) else "0"
    return str(value)


def param_entries(view: FmuView, applied: dict[str, Any]) -> list[tuple[str, int, str]]:
    """(type code, value reference, text) of each applied parameter; one line for a type the runner lacks."""
    out = []
    for name, value in applied.items():
        vr, _, size, kind = view.element[name]
        code = (FMI3_TYPES if view.fmi_version == 3 else FMI2_TYPES).get(kind)
        if code is None or size != 1:
            raise HarnessError(f"--set {name}: the native runner sets no {kind} parameter (use --runner python)")
        out.append((code, vr, _text(value, code)))
    return out


def _hex(text: str) -> str:
    return text.encode("utf-8").hex() or "-"


def _io_lines(prefix: str, b: IoBlock) -> list[str]:
    return [
        f"{prefix}_vrs {len(b.vrs)} {' '.join(map(str, b.vrs))}",
        f"{prefix}_init {len(b.init)} {' '.join(map(repr, b.init))}",
        f"{prefix}_index {len(b.index)} {' '.join(map(str, b.index))}",
        f"{prefix}_names {len(b.names)} {' '.join(_hex(n) for n in b.names)}",
    ]


def write_plan(path: Path, entries: dict[str, Any], blocks: dict[str, IoBlock], params, ramp) -> None:
    """The plan file: scalar entries (str values hex-encoded), io blocks, parameters, ramp slots."""
    lines = []
    for key, value in entries.items():
        if isinstance(value, str | Path):
            lines.append(f"{key} {_hex(str(value))}")
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise HarnessError(f"{key} {value!r}: not a finite number")
            lines.append(f"{key} {value!r}")
        else:
            lines.append(f"{key} {int(value)}")
    for prefix, block in blocks.items():
        lines += _io_lines(prefix, block)
    lines += [f"param {code} {vr} {_hex(text)}" for code, vr, text in params]
    lines += [f"ramp {slot} {bias!r} {du!r}" for slot, bias, du in ramp]
    Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")


def write_reference(path: Path, rows: np.ndarray) -> None:
    """The controller's led reference, one row of x_ref … z_ref per step, raw float64."""
    np.ascontiguousarray(rows, dtype="<f8").reshape(-1, len(POSE_REF)).tofile(path)
