"""The FMI 2.0 model description of an FMU, written from its interface (docs/fmus/README.md §1).

Used by every FMI 2.0 kind (:mod:`.kinds`: the Python FMUs and the native ones); what
differs between kinds is the :class:`Flavour` (generation tool, execution tool, source files).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from xml.etree import ElementTree as ET

from ..plant_model.conventions import VERSION
from .interfaces.spec import UNIT_DEFINITIONS, Interface, Variable

__all__ = ["Flavour", "model_description", "number_text", "LOG_CATEGORIES", "AUTHOR", "LICENSE"]

AUTHOR, LICENSE = "stage6dof", "MIT"
# The log categories of every FMU of ours ({fmi}: fmi2 or fmi3, the status type's prefix).
LOG_CATEGORIES = (
    ("logStatusWarning", "Log messages with {fmi}Warning status."),
    ("logStatusDiscard", "Log messages with {fmi}Discard status."),
    ("logStatusError", "Log messages with {fmi}Error status."),
    ("logStatusFatal", "Log messages with {fmi}Fatal status."),
    ("logAll", "Log all messages."),
)


@dataclass(frozen=True)
class Flavour:
    """What a kind puts into its FMI 2.0 model description besides the interface."""

    generation_tool: str
    needs_execution_tool: bool
    source_files: tuple[str, ...] = ()


def number_text(var_type: str, value: Any) -> str:
    """A value as model-description text: Reals round-trip (``repr``), Booleans ``true``/``false``."""
    if var_type == "Real":
        return repr(float(value))
    if var_type == "Boolean":
        return "true" if value else "false"
    return str(value)


def co_simulation_flags(interface: Interface) -> dict[str, str]:
    """The capability flags every kind of this FMU states alike (FMI 2.0 names)."""
    return {
        "canHandleVariableCommunicationStepSize": "true" if interface.variable_step else "false",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
    }


def default_experiment(interface: Interface, step_s: float) -> dict[str, str]:
    """``DefaultExperiment``: start 0, the interface's stop time, the FMU's sample time as step."""
    return {"startTime": "0.0", "stopTime": repr(float(interface.stop_time_s)), "stepSize": repr(float(step_s))}


def _scalar_variable(parent: ET.Element, var: Variable, vr: int, start: Any) -> None:
    attrs = {"name": var.name, "valueReference": str(vr), "description": var.description}
    attrs.update({"causality": var.causality, "variability": var.variability})
    if var.initial is not None:
        attrs["initial"] = var.initial
    sv = ET.SubElement(parent, "ScalarVariable", attrs)
    typed = {"start": number_text(var.type, start)}
    if var.unit:
        typed["unit"] = var.unit
    for key, limit in (("min", var.minimum), ("max", var.maximum)):
        if limit is not None:
            typed[key] = number_text(var.type, limit)
    ET.SubElement(sv, var.type, typed)


def _units(root: ET.Element, interface: Interface) -> None:
    used = sorted({v.unit for v in interface.variables if v.unit})
    if used:
        units = ET.SubElement(root, "UnitDefinitions")
        for name in used:
            unit = ET.SubElement(units, "Unit", {"name": name})
            ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNIT_DEFINITIONS[name].items()})


def model_description(interface: Interface, starts: Sequence[Any], step_s: float, flavour: Flavour) -> bytes:
    """The FMI 2.0 model description (guid ``{}``: :func:`.archive.set_guid` puts the content's in)."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": interface.name,
            "guid": "{}",
            "generationTool": flavour.generation_tool,
            "variableNamingConvention": "structured",
            "description": interface.description,
            "author": AUTHOR,
            "license": LICENSE,
            "version": VERSION,
        },
    )
    cs = {"needsExecutionTool": "true" if flavour.needs_execution_tool else "false", **co_simulation_flags(interface)}
    cs.update({"modelIdentifier": interface.name, "canNotUseMemoryManagementFunctions": "true"})
    cs_el = ET.SubElement(root, "CoSimulation", cs)
    if flavour.source_files:
        files = ET.SubElement(cs_el, "SourceFiles")
        for name in flavour.source_files:
            ET.SubElement(files, "File", {"name": name})
    _units(root, interface)
    cats = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name, "description": text.format(fmi="fmi2")})
    ET.SubElement(root, "DefaultExperiment", default_experiment(interface, step_s))
    mv = ET.SubElement(root, "ModelVariables")
    for vr, (var, start) in enumerate(zip(interface.variables, starts, strict=True)):
        _scalar_variable(mv, var, vr, start)
    outputs = ET.SubElement(ET.SubElement(root, "ModelStructure"), "Outputs")
    for index, var in enumerate(interface.variables, start=1):
        if var.causality == "output":  # every FMU of ours acts inside doStep: no direct feedthrough
            ET.SubElement(outputs, "Unknown", {"index": str(index), "dependencies": ""})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
