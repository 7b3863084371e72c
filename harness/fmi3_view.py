"""FMI 3.0 variables as the scalars the master wires, records and scores (docs/interfaces.md §5).

An FMI 3.0 FMU of ours has array variables — ``V[6]``, ``pose[6]``, ``pose_meas[6]``,
``pose_ref[6]``, ``delta[6]`` — where the FMI 2.0 kind has six scalars. The master sees
every element as a scalar with the FMI 2.0 name of the same axis (``pose_meas[0]`` is
``x_meas``, ``V[2]`` is ``V_3``: the axis-name rule), so an FMI 3.0 FMU connects by name
to FMI 2.0 ones and the recorded columns, metrics and HIL signal lists keep the scalar
names. Any other array's elements are named ``name[i]``. Each scalar gets a synthetic
value reference ``(vr << ELEMENT_BITS) | i`` that :class:`~harness.fmu3_instance.Fmu3Instance`
maps back to the FMI 3.0 variable and its element.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import prod

from fmpy.model_description import ModelDescription, ModelVariable

from ..plant_model.conventions import DELTAS, POSE_MEAS, POSE_REF, POSE_TRUE, VOLTAGES

__all__ = ["ARRAY_AXES", "ELEMENT_BITS", "Element", "scalar_view"]

ARRAY_AXES: dict[str, tuple[str, ...]] = {
    "V": VOLTAGES,
    "pose": POSE_TRUE,
    "pose_meas": POSE_MEAS,
    "pose_ref": POSE_REF,
    "delta": DELTAS,
}
ELEMENT_BITS = 16
# FMI 3.0 types → the FMI 2.0 kind the master handles them as
KIND = {"Float64": "Real", "Float32": "Real", "Int32": "Integer", "Int16": "Integer", "Int8": "Integer",
        "UInt16": "Integer", "UInt8": "Integer", "Boolean": "Boolean", "String": "String"}  # fmt: skip


@dataclass(frozen=True)
class Element:
    """Where a scalar lives: the FMI 3.0 variable's value reference, its element, its size, its type."""

    vr: int
    index: int
    size: int
    type: str


def _size(v: ModelVariable) -> int:
    if any(d.valueReference is not None for d in v.dimensions):
        raise ValueError(f"variable {v.name!r}: a dimension set by a structural parameter is not supported")
    return prod(int(d.start) for d in v.dimensions) if v.dimensions else 1


def _names(v: ModelVariable, size: int) -> tuple[str, ...]:
    if size == 1 and not v.dimensions:
        return (v.name,)
    axes = ARRAY_AXES.get(v.name)
    if axes is not None and len(axes) == size:
        return axes
    return tuple(f"{v.name}[{i}]" for i in range(size))


def scalar_view(md: ModelDescription) -> tuple[dict[str, ModelVariable], dict[int, Element]]:
    """The FMU's variables as scalars by name, and each synthetic value reference's element."""
    scalars: dict[str, ModelVariable] = {}
    elements: dict[int, Element] = {}
    for v in md.modelVariables:
        if v.causality == "independent" or v.type not in KIND:
            continue
        size = _size(v)
        starts = str(v.start).split() if v.start is not None and size > 1 else [v.start] * size
        for i, name in enumerate(_names(v, size)):
            key = (v.valueReference << ELEMENT_BITS) | i
            scalars[name] = ModelVariable(
                name=name, valueReference=key, type=KIND[v.type], causality=v.causality, variability=v.variability,
                initial=v.initial, start=starts[i] if i < len(starts) else None, min=v.min, max=v.max, unit=v.unit,
                description=v.description,
            )  # fmt: skip
            elements[key] = Element(v.valueReference, i, size, v.type)
    return scalars, elements
