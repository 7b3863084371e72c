"""Build the native FMUs also as FMI 3.0 co-simulation FMUs with array variables, from the same sources.

``python -m stage6dof.fmus.build --kind fmi3`` (and ``make fmus``) writes
``<fmu folder>/fmi3/<Model>.fmu`` for every native FMU of :data:`.native.NATIVE`. The model
file, the algorithms, the generated headers and the compile step are the native FMI 2.0
FMU's (:mod:`.native`); what differs:

- the glue: ``fmus/c/s6d_fmi3.c`` over the same model hooks (``s6d_model.h``), with the
  standard's FMI 3.0 headers, ending the unity source ``<Model>.c`` in place of s6d_fmi2.c;
- ``modelDescription.xml`` (FMI 3.0): the FMI 2.0 model description's variables, the six
  scalars of an axis group as one Float64 array of dimension 6 (INTERFACES.md §5: ``V``,
  ``pose``, ``pose_meas``, ``pose_ref``, ``delta``, axis order x, y, alpha, theta_x,
  theta_y, z), every other variable a scalar of the same name (Real → Float64, Integer →
  Int32, Boolean, String); the independent variable ``time``; every output with
  ``dependencies=""``; units with display units (m shown in µm, rad in µrad); the content
  GUID (:mod:`.archive`) as ``instantiationToken``;
- ``sources/<Model>_fmi3_map.h``: per FMI 3.0 value reference its FMI 2.0 ones
  (``fmus/c/s6d_fmi3_map.h``), so the hooks stay scalar;
- ``sources/buildDescription.xml`` (FMI 3.0 §2.6): what to compile, so an importer builds
  the binary from the sources alone;
- ``binaries/x86_64-linux/<Model>.so`` and, with Debian's mingw-w64,
  ``binaries/x86_64-windows/<Model>.dll`` (FMI 3.0 platform names).
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from ..plant_model.conventions import DELTAS, FMI3_TYPES, POSE_MEAS, POSE_REF, POSE_TRUE, VERSION, VOLTAGES
from ..plant_model.parameters import load_parameters
from . import archive, native
from .adapters.base import UNIT_DEFINITIONS

__all__ = [
    "ARRAYS",
    "Fmi3Variable",
    "fmi3_variables",
    "model_description",
    "map_header",
    "build_description",
    "build_fmi3_fmu",
    "LINUX",
    "WINDOWS",
]

LINUX, WINDOWS = "x86_64-linux", "x86_64-windows"
MAP_TYPES = {
    "Float64": "S6D_FMI3_FLOAT64",
    "Int32": "S6D_FMI3_INT32",
    "Boolean": "S6D_FMI3_BOOLEAN",
    "String": "S6D_FMI3_STRING",
}
# The FMI 3.0 array variables (INTERFACES.md §5): name, its FMI 2.0 scalars in order, what it is.
ARRAYS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("V", VOLTAGES, "commanded voltages of the six PEAs"),
    ("pose", POSE_TRUE, "true pose"),
    ("pose_meas", POSE_MEAS, "measured pose"),
    ("pose_ref", POSE_REF, "reference pose"),
    ("delta", DELTAS, "elongations of the six legs"),
)
DISPLAY_UNITS = {"m": ("µm", 1e6), "rad": ("µrad", 1e6)}
UNITS_ALWAYS = ("m", "rad", "V", "s")
FMI2_GLUE = ("s6d_fmi2.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_GLUE = ("s6d_fmi3.c", "s6d_fmi3_map.h", "fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
# Compiler options the sources need for our results bit for bit (TOOLCHAIN.md: a fused
# multiply-add changes them); the build description passes them on.
COMPILER_OPTIONS = "-ffp-contract=off"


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


def _scalar(sv: ET.Element) -> Fmi3Variable:
    typed = sv[0]
    return Fmi3Variable(
        sv.get("name"),
        FMI3_TYPES[typed.tag],
        sv.get("causality"),
        sv.get("variability"),
        (int(sv.get("valueReference")),),
        start=(typed.get("start"),) if typed.get("start") is not None else (),
        initial=sv.get("initial"),
        description=sv.get("description"),
        unit=typed.get("unit"),
        minimum=typed.get("min"),
        maximum=typed.get("max"),
    )


def _array(name: str, what: str, members: list[ET.Element]) -> Fmi3Variable:
    parts = [_scalar(sv) for sv in members]
    first = parts[0]
    for p in parts:
        if (p.type, p.causality, p.variability, p.initial) != (
            first.type,
            first.causality,
            first.variability,
            first.initial,
        ) or p.type != "Float64":
            raise ValueError(f"FMI 3.0 array {name}: {p.name} differs from {first.name} in kind or causality")
    units = {p.unit for p in parts}
    unit = units.pop() if len(units) == 1 else None
    names = ", ".join(p.name for p in parts)
    unit_text = unit or ", ".join(p.unit or "1" for p in parts)
    return Fmi3Variable(
        name,
        "Float64",
        first.causality,
        first.variability,
        tuple(p.fmi2_vrs[0] for p in parts),
        start=tuple(p.start[0] for p in parts) if all(p.start for p in parts) else (),
        initial=first.initial,
        description=f"{what}: the FMI 2.0 scalars {names} ({unit_text})",
        unit=unit,
    )


def fmi3_variables(fmi2_root: ET.Element) -> list[Fmi3Variable]:
    """The FMI 3.0 variables of an FMI 2.0 model description, in value-reference order.

    ``time`` first (value reference 0), then the FMI 2.0 variables in their order, where the
    first scalar of a complete axis group (:data:`ARRAYS`) stands for its array.
    """
    svs = list(fmi2_root.find("ModelVariables"))
    by_name = {sv.get("name"): sv for sv in svs}
    group_of = {m: group for group in ARRAYS if all(m in by_name for m in group[1]) for m in group[1]}
    out, done = [TIME], set()
    for sv in svs:
        group = group_of.get(sv.get("name"))
        if group is None:
            out.append(_scalar(sv))
        elif group[0] not in done:
            done.add(group[0])
            out.append(_array(group[0], group[2], [by_name[m] for m in group[1]]))
    return out


# --------------------------------------------------------------------------------------
# the model description


def _num_text(text: str) -> str:
    return repr(float(text))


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
            attrs[key] = value if v.type != "Float64" else _num_text(value)
    if v.start and v.type != "String":
        attrs["start"] = " ".join(_num_text(s) if v.type == "Float64" else s for s in v.start)
    el = ET.SubElement(parent, v.type, attrs)
    if v.type == "String" and v.start:
        ET.SubElement(el, "Start", {"value": v.start[0]})
    if v.is_array:
        ET.SubElement(el, "Dimension", {"start": str(v.size)})


def _unit_definitions(root: ET.Element, fmi2_root: ET.Element) -> None:
    """The FMI 2.0 description's units, with m, rad, V and s always, and the display units."""
    units = {u.get("name"): u.find("BaseUnit") for u in fmi2_root.iterfind("UnitDefinitions/Unit")}
    for name in UNITS_ALWAYS:
        if name not in units:
            units[name] = ET.Element("BaseUnit", {k: str(e) for k, e in UNIT_DEFINITIONS[name].items()})
    defs = ET.SubElement(root, "UnitDefinitions")
    for name in sorted(units):
        unit = ET.SubElement(defs, "Unit", {"name": name})
        unit.append(units[name])
        if name in DISPLAY_UNITS:
            shown, factor = DISPLAY_UNITS[name]
            ET.SubElement(unit, "DisplayUnit", {"name": shown, "factor": repr(factor)})


def _co_simulation(root: ET.Element, spec: native.NativeSpec, cs2: ET.Element) -> None:
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": spec.name,
            "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "true",
            "canSerializeFMUState": "true",
            "providesDirectionalDerivatives": "false",
            "providesAdjointDerivatives": "false",
            "providesPerElementDependencies": "false",
            "canHandleVariableCommunicationStepSize": cs2.get("canHandleVariableCommunicationStepSize"),
            "maxOutputDerivativeOrder": "0",
            "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false",
            "hasEventMode": "false",
            "providesEvaluateDiscreteStates": "false",
        },
    )


def model_description(spec: native.NativeSpec, fmi2_md: bytes) -> tuple[bytes, list[Fmi3Variable]]:
    """The FMI 3.0 model description (no instantiationToken yet) of the native FMU whose FMI 2.0 one is given."""
    src = ET.fromstring(fmi2_md)
    keep = ("modelName", "description", "author", "version", "license")
    root = ET.Element("fmiModelDescription", {"fmiVersion": "3.0", **{k: src.get(k) for k in keep if src.get(k)}})
    root.set("generationTool", f"stage6dof {VERSION} (native C, FMI 3.0)")
    root.set("variableNamingConvention", "structured")
    _co_simulation(root, spec, src.find("CoSimulation"))
    _unit_definitions(root, src)
    cats = ET.SubElement(root, "LogCategories")
    for c in src.iterfind("LogCategories/Category"):
        ET.SubElement(
            cats, "Category", {"name": c.get("name"), "description": c.get("description", "").replace("fmi2", "fmi3")}
        )
    variables = fmi3_variables(src)
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(variables):
        _variable_element(mv, v, vr)
    ms = ET.SubElement(root, "ModelStructure")
    for vr, v in enumerate(variables):
        if v.causality == "output":  # every FMU of ours acts inside doStep (INTERFACES.md §5)
            ET.SubElement(ms, "Output", {"valueReference": str(vr), "dependencies": ""})
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True), variables


# --------------------------------------------------------------------------------------
# the sources


def map_header(spec: native.NativeSpec, variables: list[Fmi3Variable]) -> str:
    """``<Model>_fmi3_map.h``: per FMI 3.0 value reference its name, type, size and FMI 2.0 value references."""
    guard = f"S6D_{spec.name.upper()}_FMI3_MAP_H"
    rows, vrs = [], []
    for vr, v in enumerate(variables):
        rows.append(f'    {{"{v.name}", {MAP_TYPES[v.type]}, {v.size}u, {len(vrs)}u}}, /* {vr} */')
        vrs += v.fmi2_vrs
    if variables[0] is not TIME:
        raise AssertionError("value reference 0 must be time (S6D_FMI3_TIME_VR)")
    return "\n".join(
        [
            f"/* Generated by stage6dof.fmus.fmi3 from the {spec.name} model description: do not edit. */",
            f"#ifndef {guard}",
            f"#define {guard}",
            "",
            '#include "s6d_fmi3_map.h"',
            "",
            f"#define S6D_FMI3_NVARS {len(variables)}u",
            "static const s6d_fmi3_var S6D_FMI3_VARS[S6D_FMI3_NVARS] = {",
            *rows,
            "};",
            f"static const unsigned S6D_FMI3_FMI2_VRS[{max(len(vrs), 1)}] = {{{', '.join(map(str, vrs)) or '0'}}};",
            "",
            "#endif",
            "",
        ]
    )


def build_description(spec: native.NativeSpec, separate: Sequence[str]) -> bytes:
    """``sources/buildDescription.xml`` (FMI 3.0 §2.6): the unity file, any separate source, libm."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": spec.name})
    files = ET.SubElement(bc, "SourceFileSet", {"language": "C99", "compilerOptions": COMPILER_OPTIONS})
    for name in (f"{spec.name}.c", *separate):
        ET.SubElement(files, "SourceFile", {"name": name})
    ET.SubElement(bc, "Library", {"name": "m", "external": "true", "description": "the C math library (libm)"})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _unity_glue(spec: native.NativeSpec) -> tuple[str, ...]:
    return f"{spec.name}_fmi3_map.h", "s6d_fmi3.c"


def _stage_sources(spec: native.NativeSpec, sources: Path, inputs: native.Inputs, slave, variables) -> list[str]:
    """The native FMU's sources with the FMI 3.0 glue in place of the FMI 2.0 one; returns the separate ones."""
    native._stage_sources(spec, inputs, sources)
    for name in FMI2_GLUE:
        (sources / name).unlink()
    for name in FMI3_GLUE:
        shutil.copyfile(native.GLUE / name, sources / name)
    glue = _unity_glue(spec)
    (sources / glue[0]).write_text(map_header(spec, variables), encoding="utf-8")
    unity = native.unity_source(spec, native.unity_prelude(sources), glue)
    (sources / f"{spec.name}.c").write_text(unity, encoding="utf-8")
    native.seal_sources(spec, sources, glue)
    (sources / f"{spec.name}_vars.h").write_text(native.vars_header(spec, slave), encoding="utf-8")
    separate = native.separate_sources(spec, sources, glue)
    (sources / "buildDescription.xml").write_bytes(build_description(spec, separate))
    return separate


# --------------------------------------------------------------------------------------
# the FMU


def build_fmi3_fmu(
    spec: native.NativeSpec, out_dir: Path, parameter_file: Path, generation: native.Generation | None = None
) -> Path:
    """Build ``out_dir/<name>.fmu`` (FMI 3.0) from ``parameter_file``; returns its path."""
    inputs = native.Inputs(Path(parameter_file), load_parameters(parameter_file), generation or native.Generation())
    with tempfile.TemporaryDirectory(prefix=f"s6d_fmi3_{spec.name}_") as tmp:
        root = Path(tmp) / "fmu"
        resources = root / "resources"
        resources.mkdir(parents=True)
        shutil.copyfile(parameter_file, resources / "stage6dof.toml")
        native._prepare_resources(spec, resources, parameter_file)
        slave = native._adapter(spec, resources, spec.fixed(inputs))
        sources = root / "sources"
        md, variables = model_description(spec, native.model_description(spec, slave, inputs, ()))
        _stage_sources(spec, sources, inputs, slave, variables)
        guid = archive.content_guid(md, native._members_of(root))
        (sources / native.GUID_HEADER).write_text(f'#define S6D_FMU_GUID "{guid}"\n', encoding="utf-8")
        (resources / "fmu_guid.txt").write_text(guid + "\n", encoding="utf-8")
        (root / "modelDescription.xml").write_bytes(archive.set_guid(md, guid, "instantiationToken"))
        glue = _unity_glue(spec)
        native.compile_binary(sources, spec, root / "binaries" / LINUX / f"{spec.name}.so", glue=glue)
        if native.mingw():
            native.compile_binary(sources, spec, root / "binaries" / WINDOWS / f"{spec.name}.dll", native.mingw(), glue)
        return archive.write_fmu(Path(out_dir) / f"{spec.name}.fmu", native._members_of(root))
