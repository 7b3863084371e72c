"""SSP 1.0 export of the closed loop (README "SSP"; docs/interfaces.md §1, §5): an ``.ssp`` that fmpy and libcosim load.

The archive holds ``SystemStructure.ssd`` and the three FMUs under ``resources/``. Only
connected connectors are declared (fmpy's SSP simulator sets every declared input from
its connector each step). Parameter bindings carry the run's parameters (libcosim
honours them; fmpy's simulator ignores them: pass :func:`parameter_set` to it). The
step is in the OSP annotation and in ``DefaultExperiment`` (libcosim, docs/toolchain.md).
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement, tostring

from fmpy import read_model_description

from ..plant_model.conventions import FMI_VALUE_TYPES, JACOBI, fmi_value
from .errors import SystemError_
from .system import Component, Connection, SystemDescription, check_system

__all__ = ["system_to_ssd", "parameter_set", "load_ssp"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}


def _q(prefix: str, tag: str) -> str:
    return f"{prefix}:{tag}"


def _value_element(parent: Element, kind: str, value: Any) -> None:
    v = fmi_value(kind, value)
    text = ("true" if v else "false") if kind == "Boolean" else repr(v) if kind == "Real" else str(v)
    SubElement(parent, _q("ssv", kind), {"value": text})


def system_to_ssd(desc: SystemDescription, fmu_names: dict[str, str]) -> bytes:
    """The ``.ssd`` of a checked system; ``fmu_names`` maps component → file name in resources/."""
    checked = check_system(desc)
    root = Element(
        _q("ssd", "SystemStructureDescription"),
        {
            **{f"xmlns:{k}": v for k, v in NS.items()},
            "version": "1.0",
            "name": "stage6dof",
        },
    )
    system = SubElement(root, _q("ssd", "System"), {"name": "closed_loop"})
    elements = SubElement(system, _q("ssd", "Elements"))
    used: dict[str, list[tuple[str, str, str]]] = {c.name: [] for c in desc.components}
    for sc, s, tc, t in checked.connections:
        used[sc].append((s.name, "output", FMI_VALUE_TYPES[s.type]))
        used[tc].append((t.name, "input", FMI_VALUE_TYPES[t.type]))
    for comp in desc.components:
        el = SubElement(
            elements,
            _q("ssd", "Component"),
            {
                "name": comp.name,
                "type": "application/x-fmu-sharedlibrary",
                "source": f"resources/{fmu_names[comp.name]}",
            },
        )
        conns = SubElement(el, _q("ssd", "Connectors"))
        for name, kind, typ in used[comp.name]:
            c = SubElement(conns, _q("ssd", "Connector"), {"name": name, "kind": kind})
            SubElement(c, _q("ssc", typ))
        if comp.parameters:
            bindings = SubElement(el, _q("ssd", "ParameterBindings"))
            binding = SubElement(bindings, _q("ssd", "ParameterBinding"))
            values = SubElement(binding, _q("ssd", "ParameterValues"))
            pset = SubElement(values, _q("ssv", "ParameterSet"), {"version": "1.0", "name": f"{comp.name}_parameters"})
            params = SubElement(pset, _q("ssv", "Parameters"))
            for pname, value in comp.parameters.items():
                v = checked.variables[comp.name][pname]
                p = SubElement(params, _q("ssv", "Parameter"), {"name": pname})
                _value_element(p, FMI_VALUE_TYPES[v.type], value)
    connections = SubElement(system, _q("ssd", "Connections"))
    for sc, s, tc, t in checked.connections:
        SubElement(
            connections,
            _q("ssd", "Connection"),
            {
                "startElement": sc,
                "startConnector": s.name,
                "endElement": tc,
                "endConnector": t.name,
            },
        )
    annotations = SubElement(system, _q("ssd", "Annotations"))
    ann = SubElement(annotations, _q("ssc", "Annotation"), {"type": "com.opensimulationplatform"})
    info = SubElement(ann, _q("osp", "SimulationInformation"))
    SubElement(info, _q("osp", "FixedStepMaster"), {"description": "FixedStepAlgorithm", "stepSize": repr(desc.step_s)})
    SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(desc.stop_s)})
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8")


def parameter_set(desc: SystemDescription) -> Any:
    """The system's parameters as an fmpy ``ParameterSet`` (fmpy's SSP simulator ignores bindings)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet

    pset = ParameterSet()
    pset.parameters = []
    for comp in desc.components:
        md = read_model_description(str(comp.fmu))
        types = {v.name: v.type for v in md.modelVariables}
        for name, value in comp.parameters.items():
            p = Parameter()
            p.name, p.type, p.value = f"{comp.name}.{name}", FMI_VALUE_TYPES[types[name]], value
            pset.parameters.append(p)
    return pset


def _value(parent: Element, where: str) -> Any:
    for child in parent:
        tag = child.tag.split("}")[-1]
        raw = child.get("value")
        if raw is None:
            continue
        if tag == "Real":
            return _number(float, raw, f"{where} Real value")
        if tag in ("Integer", "Enumeration"):
            return _number(int, raw, f"{where} {tag} value")
        if tag == "Boolean":
            if raw.strip().lower() not in ("true", "false", "1", "0"):
                raise SystemError_(f"{where}: Boolean value {raw!r} is not true or false")
            return raw.strip().lower() in ("true", "1")
        if tag == "String":
            return raw
    raise SystemError_(f"{where}: no value")


def _number(kind: type, raw: str, where: str) -> Any:
    try:
        return kind(raw)
    except ValueError:
        raise SystemError_(f"{where}: {raw!r} is not a number") from None


def _ssd_of(path: Path) -> tuple[Path, Path]:
    """(the .ssd file, the folder its sources are relative to); an .ssp is extracted first."""
    if path.suffix.lower() != ".ssp":
        return path, path.parent
    folder = Path(tempfile.mkdtemp(prefix="stage6dof_ssp_"))
    atexit.register(shutil.rmtree, folder, True)  # the FMUs are used until the process ends
    try:
        with zipfile.ZipFile(path) as z:
            z.extractall(folder)
    except (OSError, zipfile.BadZipFile) as exc:
        raise SystemError_(f"{path}: not a readable SSP archive ({exc})") from None
    ssd = folder / "SystemStructure.ssd"
    if not ssd.is_file():
        raise SystemError_(f"{path}: the archive has no SystemStructure.ssd")
    return ssd, folder


def _local(el: Element) -> str:
    return el.tag.split("}")[-1]


def _elements(system: Element, origin: str, folder: Path) -> tuple[list[Component], list[Connection]]:
    """The System's components (with their parameter bindings) and connections."""
    comps, conns = [], []
    for el in system.iter():
        if _local(el) == "Component":
            name, source = el.get("name"), el.get("source")
            if not name or not source:
                raise SystemError_(f"{origin}: a Component needs a name and a source")
            params: dict[str, Any] = {}
            for p in el.iter():
                if _local(p) == "Parameter" and p.get("name"):
                    params[p.get("name")] = _value(p, f"{origin}: {name}.{p.get('name')}")
            comps.append(Component(name, folder / source, params))
        elif _local(el) == "Connection":
            conns.append(
                Connection(
                    f"{el.get('startElement')}.{el.get('startConnector')}",
                    f"{el.get('endElement')}.{el.get('endConnector')}",
                )
            )
    return comps, conns


def _step_stop(root: Element, origin: str) -> tuple[float | None, float | None]:
    """The step (OSP FixedStepMaster, else DefaultExperiment) and the stop time (DefaultExperiment)."""
    step = stop = None
    for el in root.iter():
        if _local(el) == "FixedStepMaster" and el.get("stepSize"):
            step = _number(float, el.get("stepSize"), f"{origin}: FixedStepMaster stepSize")
        if _local(el) == "DefaultExperiment":
            if el.get("stopTime"):
                stop = _number(float, el.get("stopTime"), f"{origin}: DefaultExperiment stopTime")
            if step is None and el.get("stepSize"):
                step = _number(float, el.get("stepSize"), f"{origin}: DefaultExperiment stepSize")
    return step, stop


def load_ssp(path: Path) -> SystemDescription:
    """A system description from an SSP 1.0 ``.ssp`` (extracted next to it) or ``.ssd``.

    Components (their ``source`` FMUs), parameter bindings (inline parameter sets),
    connections; the step from the OSP annotation or ``DefaultExperiment/@stepSize``, the
    stop time from ``DefaultExperiment``. SSP names no stepping order, so the coupling is
    Jacobi, as in the SSP tools (libcosim, fmpy's SSP simulator).
    """
    path = Path(path)
    if path.is_dir():
        raise SystemError_(f"SSP file {str(path)!r} is a folder, not a file")
    if not path.is_file():
        raise SystemError_(f"SSP file {str(path)!r} does not exist")
    ssd, folder = _ssd_of(path)
    origin = str(path)  # messages name the user's file, not the extracted copy
    try:
        root = ET.parse(ssd).getroot()
    except (OSError, ET.ParseError) as exc:
        raise SystemError_(f"{origin}: not a readable SSP system structure ({exc})") from exc

    system = next((el for el in root if _local(el) == "System"), None)
    if system is None:
        raise SystemError_(f"{origin}: no System element")
    comps, conns = _elements(system, origin, folder)
    step, stop = _step_stop(root, origin)
    if step is None:
        raise SystemError_(f"{origin}: no step size (OSP FixedStepMaster or DefaultExperiment stepSize)")
    return SystemDescription(
        tuple(comps),
        tuple(conns),
        step_s=step,
        stop_s=stop if stop is not None else 1.0,
        coupling=JACOBI,
        origin=str(path),
    )
