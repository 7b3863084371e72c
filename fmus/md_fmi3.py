"""The FMI 3.0 model description of an FMU, written from its interface (docs/interfaces.md §5).

The interface's array groups (:class:`.interfaces.spec.Group` with ``array``) are Float64
arrays of dimension 6 (``V``, ``pose``, ``pose_meas``, ``pose_ref``, ``delta``, axis order
x, y, alpha, theta_x, theta_y, z), every other variable a scalar of the same name (Real →
Float64, Integer → Int32, Boolean, String); the independent variable ``time`` first (value
reference 0); every output with ``dependencies=""``; units with display units (m shown in
µm, rad in µrad); ``instantiationToken`` set by :func:`.archive.set_guid`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from xml.etree import ElementTree as ET

from ..plant_model.conventions import FMI3_TYPES, VERSION
from .interfaces.spec import UNIT_DEFINITIONS, Group, Interface, Variable
from .md_fmi2 import AUTHOR, LICENSE, LOG_CATEGORIES, co_simulation_flags, default_experiment, number_text

__all__ = ["Fmi3Variable", "fmi3_variables", "model_description", "TIME", "DISPLAY_UNITS"]

DISPLAY_UNITS = {"m": ("µm", 1e6), "rad": ("µrad", 1e6)}
UNITS_ALWAYS = ("m", "rad", "V", "s")


@dataclass(frozen=True)
class Fmi3Variable:
    """One FMI 3.0 variable and the FMI 2.0 value references it stands for (empty: ``time``)."""

    name: str
    type: str  # Float64, Int32, Boolean, String
    causality: str
    variability: str
    fmi2_vrs: tuple[int, ...]
    start: tuple[str, ...] = ()
    initial: str | None = None
    description: str | None = None
    unit: str | None = None
    minimum: str | None = None
    maximum: str | None = None

    @property
    def size(self) -> int:
        return max(len(self.fmi2_vrs), 1)

    @property
    def is_array(self) -> bool:
        return len(self.fmi2_vrs) > 1


TIME = Fmi3Variable("time", "Float64", "independent", "continuous", (), description="simulation time", unit="s")


def _limit(var: Variable, value: Any) -> str | None:
    return None if value is None else number_text(var.type, value)


def _scalar(var: Variable, vr: int, start: Any) -> Fmi3Variable:
    return Fmi3Variable(
        var.name,
        FMI3_TYPES[var.type],
        var.causality,
        var.variability,
        (vr,),
        start=(number_text(var.type, start),),
        initial=var.initial,
        description=var.description,
        unit=var.unit,
        minimum=_limit(var, var.minimum),
        maximum=_limit(var, var.maximum),
    )


def _array(group: Group, first_vr: int, starts: Sequence[Any]) -> Fmi3Variable:
    parts = [_scalar(v, first_vr + i, starts[i]) for i, v in enumerate(group.variables)]
    first = parts[0]
    for p in parts:
        same = (p.type, p.causality, p.variability, p.initial) == (
            first.type,
            first.causality,
            first.variability,
            first.initial,
        )
        if not same or p.type != "Float64":
            raise ValueError(f"FMI 3.0 array {group.array}: {p.name} differs from {first.name} in kind or causality")
    units = {p.unit for p in parts}
    unit = units.pop() if len(units) == 1 else None
    names = ", ".join(p.name for p in parts)
    unit_text = unit or ", ".join(p.unit or "1" for p in parts)
    return Fmi3Variable(
        group.array or "",
        "Float64",
        first.causality,
        first.variability,
        tuple(p.fmi2_vrs[0] for p in parts),
        start=tuple(p.start[0] for p in parts),
        initial=first.initial,
        description=f"{group.what}: the FMI 2.0 scalars {names} ({unit_text})",
        unit=unit,
    )


def fmi3_variables(interface: Interface, starts: Sequence[Any]) -> list[Fmi3Variable]:
    """The FMI 3.0 variables, in value-reference order: ``time``, then the members (an array group as one array)."""
    out, vr = [TIME], 0
    for m in interface.members:
        scalars = m.variables if isinstance(m, Group) else (m,)
        if isinstance(m, Group) and m.array:
            out.append(_array(m, vr, starts[vr : vr + len(scalars)]))
        else:
            out += [_scalar(v, vr + i, starts[vr + i]) for i, v in enumerate(scalars)]
        vr += len(scalars)
    return out


def _variable_element(parent: ET.Element, v: Fmi3Variable, vr: int) -> None:
    attrs = {"name": v.name, "valueReference": str(vr)}
    for key, value in (
        ("description", v.description),
        ("causality", v.causality),
        ("variability", v.variability),
        ("initial", v.initial),
    ):
        if value is not None:
            attrs[key] = value
    if v.unit is not None:
        attrs["unit"] = v.unit
        if v.unit in DISPLAY_UNITS:
            attrs["displayUnit"] = DISPLAY_UNITS[v.unit][0]
    for key, value in (("min", v.minimum), ("max", v.maximum)):
        if value is not None:
            attrs[key] = value
    if v.start and v.type != "String":
        attrs["start"] = " ".join(v.start)
    el = ET.SubElement(parent, v.type, attrs)
    if v.type == "String" and v.start:
        ET.SubElement(el, "Start", {"value": v.start[0]})
    if v.is_array:
        ET.SubElement(el, "Dimension", {"start": str(v.size)})


def _unit_definitions(root: ET.Element, interface: Interface) -> None:
    """The interface's units, with m, rad, V and s always, and the display units."""
    defs = ET.SubElement(root, "UnitDefinitions")
    for name in sorted({*(v.unit for v in interface.variables if v.unit), *UNITS_ALWAYS}):
        unit = ET.SubElement(defs, "Unit", {"name": name})
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNIT_DEFINITIONS[name].items()})
        if name in DISPLAY_UNITS:
            shown, factor = DISPLAY_UNITS[name]
            ET.SubElement(unit, "DisplayUnit", {"name": shown, "factor": repr(factor)})


def _co_simulation(root: ET.Element, interface: Interface) -> None:
    flags = co_simulation_flags(interface)
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": interface.name,
            "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": flags["canBeInstantiatedOnlyOncePerProcess"],
            "canGetAndSetFMUState": flags["canGetAndSetFMUstate"],
            "canSerializeFMUState": flags["canSerializeFMUstate"],
            "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false",
            "providesPerElementDependencies": "false",
            "canHandleVariableCommunicationStepSize": flags["canHandleVariableCommunicationStepSize"],
            "maxOutputDerivativeOrder": "0",
            "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false",
            "hasEventMode": "false",
            "providesEvaluateDiscreteStates": "false",
        },
    )


def model_description(
    interface: Interface, starts: Sequence[Any], step_s: float, generation_tool: str
) -> tuple[bytes, list[Fmi3Variable]]:
    """The FMI 3.0 model description (no instantiationToken yet) and its variables."""
    attrs = {"fmiVersion": "3.0", "modelName": interface.name, "description": interface.description}
    attrs.update({"author": AUTHOR, "version": VERSION, "license": LICENSE})
    root = ET.Element("fmiModelDescription", attrs)
    root.set("generationTool", generation_tool)
    root.set("variableNamingConvention", "structured")
    _co_simulation(root, interface)
    _unit_definitions(root, interface)
    cats = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name, "description": text.format(fmi="fmi3")})
    ET.SubElement(root, "DefaultExperiment", default_experiment(interface, step_s))
    variables = fmi3_variables(interface, starts)
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(variables):
        _variable_element(mv, v, vr)
    ms = ET.SubElement(root, "ModelStructure")
    for vr, v in enumerate(variables):
        if v.causality == "output":  # every FMU of ours acts inside doStep (docs/interfaces.md §5)
            ET.SubElement(ms, "Output", {"valueReference": str(vr), "dependencies": ""})
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True), variables
