"""Build the native FMUs: the C twins behind the FMI 2.0 glue, as source and binary FMUs.

``python -m stage6dof.fmus.build --kind native`` (``make fmus``) writes
``<fmu folder>/native/{StagePlant,DMPC,PID,Trajectory}.fmu``. Each holds:

- ``modelDescription.xml``: the Python adapter's variables — the same names, causalities,
  units, value references and defaults as the Python FMU, so a host swaps one kind for the
  other without rewiring — with ``<SourceFiles>`` and no execution tool; a parameter fixed
  at generation (:class:`Generation`) has min = max = its value;
- ``sources/``: every C file it is made of, flat: the glue (``fmus/c``), the model file
  (``fmus/c/models``), the algorithms (``plant_model/c``, ``controller/c``) and the headers
  generated here from the parameter file through the Python libraries; ``<Model>.c``
  compiles all of them as one translation unit (only the FMI functions are global), so the
  four source FMUs link into one application. The DMPC also lists OSQP's generated C,
  compiled beside it with its symbols renamed (:mod:`.native_osqp`). C99 and libm only;
- ``binaries/linux64/<Model>.so`` (gcc -O2 -ffp-contract=off) and, when Debian's
  mingw-w64 is installed, ``binaries/win64/<Model>.dll``;
- ``resources/``: the parameter file it was generated from and ``fmu_guid.txt``.

The GUID is a digest of the content (:mod:`.archive`), compiled into the binaries.

What a native FMU cannot change at run time is fixed when it is generated, and
``--set NAME=VALUE`` (:func:`parse_settings`) generates another:

- DMPC: ``Np``, ``Nc``, ``loop_delay_samples``, ``sample_time`` and the design model
  (``parameter_overrides``) are fixed (defaults: the parameter file's, delay 0, no
  overrides); ``preview_samples`` goes up to ``preview_samples_max`` (default Np: every
  preview the Python DMPC accepts). Another value is refused at initialisation with a
  message naming the ``--set`` that generates it.
- PID: the margins-rule gains exist for loop delays 0, 1, 2 at the file's sample time and
  design; ``loop_delay_samples``, ``sample_time`` and ``parameter_overrides`` add one value
  each to that grid (the PID refuses a combination without gains, naming the ``--set``).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from ..controller import codegen as dmpc_codegen
from ..controller import codegen_pid_trajectory as pid_traj_codegen
from ..controller.defaults import DMPCDefaults
from ..controller.settings import DMPCSettings
from ..plant_model import codegen as plant_codegen
from ..plant_model.conventions import VERSION
from ..plant_model.parameters import StageParameters, load_parameters, parse_overrides
from . import archive, native_osqp
from .pid_gains import pid_gains_file

__all__ = [
    "NativeSpec",
    "NATIVE",
    "Generation",
    "Inputs",
    "parse_settings",
    "build_native_fmu",
    "mingw",
    "CFLAGS",
    "SET_COMMAND",
    "dmpc_generation",
    "check_generation",
]

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
GLUE = PACKAGE_ROOT / "fmus" / "c"
PLANT_C = PACKAGE_ROOT / "plant_model" / "c"
CONTROLLER_C = PACKAGE_ROOT / "controller" / "c"
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror")
GUID_HEADER = "s6d_fmu_guid.h"
# What the native FMUs' messages tell the user to run (followed by NAME=VALUE …).
SET_COMMAND = "python -m stage6dof.fmus.build --kind native --out DIR --set"
# The glue, in the unity file's order after the model file: its hooks, the value table,
# the state container, what the FMI 2.0 and 3.0 glues share, the FMI functions last.
MODEL_GLUE = ("s6d_native.c", "s6d_vartable.c", "s6d_state.c", "s6d_glue.c", "s6d_mem.c")
FMI2_GLUE = ("s6d_fmi2.c",)
GLUE_SOURCES = MODEL_GLUE + FMI2_GLUE
GLUE_HEADERS = (
    "s6d_mem.h",
    "s6d_native.h",
    "s6d_vartable.h",
    "s6d_state.h",
    "s6d_glue.h",
    "s6d_model.h",
    "fmi2Functions.h",
    "fmi2FunctionTypes.h",
    "fmi2TypesPlatform.h",
)
COMMON = (
    PLANT_C / "s6d_common.h",
    PLANT_C / "s6d_fp.h",
    CONTROLLER_C / "s6d_format.h",
    CONTROLLER_C / "s6d_format.c",
)
# Reproducible DLLs: no time stamp, no symbol table (it names gcc's temporary objects), an
# image base that does not hash the (temporary) output path.
MINGW_LINK = ("-static-libgcc", "-s", "-Wl,--no-insert-timestamp,--disable-auto-image-base")
PID_DELAYS = (0, 1, 2)  # the loop delays the PID's margins gains are always generated for


# --------------------------------------------------------------------------------------
# what is fixed at generation (--set NAME=VALUE)


@dataclass(frozen=True)
class Generation:
    """The ``--set`` values of a native build (None: the default, see the module docstring)."""

    Np: int | None = None
    Nc: int | None = None
    loop_delay_samples: int | None = None
    sample_time: float | None = None
    preview_samples_max: int | None = None
    parameter_overrides: str | None = None


_SETTING_TYPES = {
    "Np": int,
    "Nc": int,
    "loop_delay_samples": int,
    "sample_time": float,
    "preview_samples_max": int,
    "parameter_overrides": str,
}


def parse_settings(items: Sequence[str]) -> Generation:
    """``["Np=30", "sample_time=2e-4", …]`` → :class:`Generation`; ValueError naming a bad item."""
    values: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in _SETTING_TYPES:
            known = ", ".join(_SETTING_TYPES)
            raise ValueError(f"--set {item!r}: expected NAME=VALUE with NAME one of {known}")
        try:
            values[name] = _SETTING_TYPES[name](text.strip() if name != "parameter_overrides" else text)
        except ValueError:
            raise ValueError(f"--set {item!r}: {text!r} is not a {_SETTING_TYPES[name].__name__}") from None
    return Generation(**values)


@dataclass(frozen=True)
class Inputs:
    """What one native build is generated from."""

    parameter_file: Path
    params: StageParameters
    generation: Generation = Generation()


def dmpc_generation(inputs: Inputs) -> tuple[StageParameters, DMPCSettings]:
    """The DMPC's design model and generation settings (preview_samples = the largest preview).

    As the Python adapter builds its DMPC from the FMU's defaults: the design is the
    parameter file with ``parameter_overrides``, the horizons and bounds the nominal file's.
    """
    g, p = inputs.generation, inputs.params
    design = p.with_values(**parse_overrides(g.parameter_overrides)) if g.parameter_overrides else p
    d, a = DMPCDefaults.of(p), p.actuator
    Np = g.Np if g.Np is not None else d.Np
    settings = DMPCSettings.from_parameters(
        design,
        sample_time=g.sample_time if g.sample_time is not None else d.sample_time,
        Np=Np,
        Nc=g.Nc if g.Nc is not None else d.Nc,
        r_w=d.r_w,
        u_min=(a.V_min,) * 6,
        u_max=(a.V_max,) * 6,
        du_max=(d.du_max_in,) * 3 + (d.du_max_out,) * 3,
        preview_samples=g.preview_samples_max if g.preview_samples_max is not None else Np,
        loop_delay_samples=g.loop_delay_samples or 0,
    )
    return design, settings


def check_generation(inputs: Inputs) -> None:
    """ValueError, naming the value, when a native FMU cannot be generated for ``inputs.generation``.

    The DMPC's settings as DMPCSettings checks them, the fixed values within the
    adapter's limits (a parameter_overrides text as the parameter file is checked).
    """
    try:
        dmpc_generation(inputs)
        with tempfile.TemporaryDirectory(prefix="s6d_native_check_") as tmp:
            shutil.copyfile(inputs.parameter_file, Path(tmp) / "stage6dof.toml")
            _adapter(NATIVE["DMPC"], Path(tmp), NATIVE["DMPC"].fixed(inputs))
    except ValueError as exc:
        raise ValueError(f"--set: the native DMPC cannot be generated: {exc}") from None


# --------------------------------------------------------------------------------------
# the four FMUs


@dataclass(frozen=True)
class NativeSpec:
    """One native FMU: its adapter (variables), model file, algorithm sources, generated headers."""

    name: str
    adapter: tuple[str, str]  # (module inside fmus.adapters, class)
    model_file: str
    algorithms: tuple[Path, ...]
    generate: Callable[[Path, Inputs], None]  # writes the generated files into sources/
    # parameters fixed at generation: name → value (start; min = max for numbers)
    fixed: Callable[[Inputs], dict[str, Any]] = field(default=lambda inputs: {})
    # other maxima of the model description than the adapter's (compiled limits)
    maxima: Callable[[Inputs], dict[str, Any]] = field(default=lambda inputs: {})


def _plant_generate(out: Path, inputs: Inputs) -> None:
    plant_codegen.write_plant_header(out, inputs.params)


def _dmpc_generate(out: Path, inputs: Inputs) -> None:
    design, settings = dmpc_generation(inputs)
    with tempfile.TemporaryDirectory(prefix="s6d_native_dmpc_") as tmp:
        gen = dmpc_codegen.write_dmpc_sources(tmp, design, settings)
        for header in (gen.config_header, gen.data_header):
            shutil.copyfile(header, out / header.name)
        native_osqp.stage_osqp(gen, out, "DMPC_")
    text = inputs.generation.parameter_overrides or ""
    lines = [
        "/* The native DMPC FMU's generation (stage6dof.fmus.native): do not edit. */",
        "#ifndef S6D_DMPC_FMU_CONFIG_H",
        "#define S6D_DMPC_FMU_CONFIG_H",
        f"#define S6D_DMPC_FMU_OVERRIDES {_c_text(text)}",
        f"#define S6D_DMPC_FMU_SET_COMMAND {_c_text(SET_COMMAND)}",
        "#endif",
        "",
    ]
    (out / "s6d_dmpc_fmu_config.h").write_text("\n".join(lines), encoding="utf-8")


def _dmpc_fixed(inputs: Inputs) -> dict[str, Any]:
    _design, st = dmpc_generation(inputs)
    return {
        "Np": st.Np,
        "Nc": st.Nc,
        "loop_delay_samples": st.loop_delay_samples,
        "sample_time": st.sample_time,
        "parameter_overrides": inputs.generation.parameter_overrides or "",
    }


def _dmpc_maxima(inputs: Inputs) -> dict[str, Any]:
    return {"preview_samples": dmpc_generation(inputs)[1].preview_samples}


def _pid_generate(out: Path, inputs: Inputs) -> None:
    g = inputs.generation
    text = pid_traj_codegen.pid_header(
        inputs.params,
        delays=sorted({*PID_DELAYS, *([g.loop_delay_samples] if g.loop_delay_samples is not None else [])}),
        sample_times=[g.sample_time] if g.sample_time is not None else [],
        overrides=[g.parameter_overrides] if g.parameter_overrides else [],
        params_file=inputs.parameter_file,
        rebuild_command=SET_COMMAND,
    )
    (out / pid_traj_codegen.PID_HEADER).write_text(text, encoding="utf-8")


def _trajectory_generate(out: Path, inputs: Inputs) -> None:
    text = pid_traj_codegen.trajectory_header(inputs.params, params_file=inputs.parameter_file)
    (out / pid_traj_codegen.TRAJECTORY_HEADER).write_text(text, encoding="utf-8")


NATIVE: dict[str, NativeSpec] = {
    "StagePlant": NativeSpec(
        "StagePlant",
        ("stage_plant", "StagePlant"),
        "s6d_stageplant.c",
        tuple(PLANT_C / f for f in ("s6d_plant.c", "s6d_plant_params.c", "s6d_linalg.c", "s6d_rng.c")),
        _plant_generate,
    ),
    "DMPC": NativeSpec(
        "DMPC",
        ("controllers", "DMPC"),
        "s6d_dmpc_fmu.c",
        (CONTROLLER_C / "s6d_dmpc.c", CONTROLLER_C / "s6d_dmpc_osqp.c", PLANT_C / "s6d_linalg.c"),
        _dmpc_generate,
        _dmpc_fixed,
        _dmpc_maxima,
    ),
    "PID": NativeSpec("PID", ("controllers", "PID"), "s6d_pid_fmu.c", (CONTROLLER_C / "s6d_pid.c",), _pid_generate),
    "Trajectory": NativeSpec(
        "Trajectory",
        ("trajectory", "Trajectory"),
        "s6d_trajectory_fmu.c",
        (CONTROLLER_C / "s6d_trajectory.c", CONTROLLER_C / "s6d_csvref.c"),
        _trajectory_generate,
    ),
}


# --------------------------------------------------------------------------------------
# the model description and the variables header, from the Python adapter


def _adapter(spec: NativeSpec, resources: Path, fixed: dict[str, Any]) -> Any:
    """The Python adapter, its start values those of the generation (``fixed``), checked against its limits."""
    from importlib import import_module

    module = import_module(f"{__package__}.adapters.{spec.adapter[0]}")
    slave = getattr(module, spec.adapter[1])(instance_name="native-build", resources=str(resources))
    for vr, info in enumerate(slave._info):
        if info.name in fixed:
            value = slave._checks[vr](fixed[info.name])  # the adapter's own limits, its message
            slave._values[vr] = slave._starts[vr] = value
    return slave


def _c_name(name: str) -> str:
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return out if out[:1].isalpha() or out[:1] == "_" else f"_{out}"


def _num(x: Any) -> str:
    return repr(float(x)) if not isinstance(x, bool) else ("1.0" if x else "0.0")


def _c_text(s: str) -> str:
    """A C string literal of ``s`` (its UTF-8 bytes; quotes, backslashes, '?' and non-ASCII escaped)."""
    out = []
    for b in s.encode("utf-8"):
        out.append(chr(b) if 0x20 <= b < 0x7F and chr(b) not in '"\\?' else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def vars_header(spec: NativeSpec, slave: Any) -> str:
    """``<Model>_vars.h``: the variable table (S6D_VARS) and one S6D_VR_<name> per variable.

    The limits are the adapter's, so a value the Python FMU takes is taken at set time;
    a value a generation fixes otherwise is refused at initialisation by the model file,
    with the ``--set`` that generates it.
    """
    kinds = {
        "real": "S6D_VAR_REAL",
        "integer": "S6D_VAR_INTEGER",
        "boolean": "S6D_VAR_BOOLEAN",
        "string": "S6D_VAR_STRING",
    }
    caus = {"parameter": "S6D_CAUS_PARAMETER", "input": "S6D_CAUS_INPUT", "output": "S6D_CAUS_OUTPUT"}
    lines = [
        f"/* Generated by stage6dof.fmus.native from the {spec.name} adapter's variables: do not edit. */",
        f"#ifndef S6D_{spec.name.upper()}_VARS_H",
        f"#define S6D_{spec.name.upper()}_VARS_H",
        "",
        '#include "s6d_vartable.h"',
        "",
    ]
    rows = []
    for vr, (info, start) in enumerate(zip(slave._info, slave._starts, strict=True)):
        lo, hi = info.minimum, info.maximum
        text = _c_text(start) if info.kind == "string" else "NULL"
        number = "0.0" if info.kind == "string" else _num(start)
        rows.append(
            f"    {{{_c_text(info.name)}, {kinds[info.kind]}, {caus[info.causality.name]}, {number}, {text}, "
            f"{int(lo is not None)}, {int(hi is not None)}, {_num(lo or 0)}, {_num(hi or 0)}}},"
        )
        lines.append(f"#define S6D_VR_{_c_name(info.name)} {vr}")
    lines += [
        "",
        f"#define S6D_NVARS {len(rows)}",
        "static const s6d_var S6D_VARS[S6D_NVARS] = {",
        *rows,
        "};",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _limit_text(x: Any) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def model_description(spec: NativeSpec, slave: Any, inputs: Inputs, separate: Sequence[str]) -> bytes:
    """The adapter's model description, as a native co-simulation FMU with its sources."""
    root = slave.to_xml()
    root.set("generationTool", f"stage6dof {VERSION} (native C)")
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    cs.set("canHandleVariableCommunicationStepSize", "true" if spec.name in ("StagePlant", "Trajectory") else "false")
    files = ET.SubElement(cs, "SourceFiles")
    for name in (f"{spec.name}.c", *separate):
        ET.SubElement(files, "File", {"name": name})
    fixed, maxima = spec.fixed(inputs), spec.maxima(inputs)
    for sv in root.find("ModelVariables"):
        name = sv.get("name")
        if name in fixed and not isinstance(fixed[name], str):
            for attr in ("min", "max"):
                sv[0].set(attr, _limit_text(fixed[name]))
        if name in fixed:
            sv.set("description", f"{sv.get('description', '')}; fixed in this native FMU: {SET_COMMAND} {name}=…")
        if name in maxima:
            sv[0].set("max", _limit_text(maxima[name]))
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


# --------------------------------------------------------------------------------------
# sources, binaries, archive


def _unity_names(spec: NativeSpec, glue: Sequence[str] = FMI2_GLUE) -> list[str]:
    return [spec.model_file, *MODEL_GLUE, "s6d_format.c", *(p.name for p in spec.algorithms), *glue]


def unity_source(spec: NativeSpec, prelude: Sequence[str] = (), glue: Sequence[str] = FMI2_GLUE) -> str:
    """``<Model>.c``: the GUID, then ``prelude`` headers, then every source of ours, ending with
    ``glue`` (the FMI glue: s6d_fmi2.c, or the FMI 3.0 build's variable map and s6d_fmi3.c)."""
    lines = [
        f"/* {spec.name}: every source of this FMU in one translation unit (written by stage6dof). */",
        "#define S6D_UNITY 1",
        f'#include "{GUID_HEADER}"',
        *(f'#include "{n}"' for n in prelude),
        *(f'#include "{n}"' for n in _unity_names(spec, glue)),
        "",
    ]
    return "\n".join(lines)


def separate_sources(spec: NativeSpec, sources: Path, glue: Sequence[str] = FMI2_GLUE) -> list[str]:
    """Sources compiled on their own beside the unity file: every .c it does not include (the DMPC's OSQP)."""
    unity = {f"{spec.name}.c", *_unity_names(spec, glue)}
    return sorted(p.name for p in sources.glob("*.c") if p.name not in unity)


def _stage_sources(spec: NativeSpec, inputs: Inputs, sources: Path) -> list[str]:
    """Fill ``sources/``; returns the separately compiled sources."""
    sources.mkdir(parents=True)
    for name in GLUE_SOURCES + GLUE_HEADERS:
        shutil.copyfile(GLUE / name, sources / name)
    shutil.copyfile(GLUE / "models" / spec.model_file, sources / spec.model_file)
    for path in (*COMMON, *spec.algorithms, *_headers_of(spec.algorithms)):
        shutil.copyfile(path, sources / path.name)
    spec.generate(sources, inputs)
    (sources / f"{spec.name}.c").write_text(unity_source(spec, unity_prelude(sources)), encoding="utf-8")
    seal_sources(spec, sources)
    return separate_sources(spec, sources)


# The lines around a source the unity file includes (docs/realtime.md §4).
_PART_BEGIN = (
    "/* stage6dof: a part of {model}.c, which compiles every source of this FMU as one translation\n"
    " * unit (S6D_UNITY); compiled on its own it is empty: every .c of sources/ compiled as a set\n"
    " * builds the FMU. */\n"
    "#ifdef S6D_UNITY\n"
)
_PART_END = "\n#else\ntypedef int s6d_part_of_unity; /* ISO C: no empty translation unit */\n#endif /* S6D_UNITY */\n"
_SAME_BITS = '#include "s6d_fp.h" /* stage6dof: no fused multiply-add, no x87 (docs/realtime.md §5) */\n'


def seal_sources(spec: NativeSpec, sources: Path, glue: Sequence[str] = FMI2_GLUE) -> None:
    """``sources/`` as a plain set (docs/realtime.md §4, §5): each source the unity file includes
    is empty on its own; each source compiled beside it starts with the same-bits header.
    Sealing twice changes nothing."""
    for name in _unity_names(spec, glue):
        path = sources / name
        text = path.read_text(encoding="utf-8") if path.suffix == ".c" else ""
        if text and not text.startswith("/* stage6dof: a part of"):
            path.write_text(_PART_BEGIN.format(model=spec.name) + text + _PART_END, encoding="utf-8")
    for name in separate_sources(spec, sources, glue):
        path = sources / name
        text = path.read_text(encoding="utf-8")
        if not text.startswith(_SAME_BITS):
            path.write_text(_SAME_BITS + text, encoding="utf-8")


def unity_prelude(sources: Path) -> list[str]:
    """Headers the unity file includes first: the renaming of the DMPC's OSQP symbols, if staged."""
    return [native_osqp.NAMES_HEADER] if (sources / native_osqp.NAMES_HEADER).exists() else []


def _headers_of(sources: Sequence[Path]) -> list[Path]:
    """The headers ``sources`` include, directly or through each other, from their own folders (not generated ones)."""
    todo, seen, out = list(sources), set(), []
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        if path.suffix == ".h":
            out.append(path)
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.startswith('#include "'):
                other = path.parent / line.split('"')[1]
                if other.exists():
                    todo.append(other)
    return sorted(out)


def mingw() -> str | None:
    """Debian's mingw-w64 C compiler for win64 binaries, if installed."""
    return shutil.which("x86_64-w64-mingw32-gcc")


def compile_binary(
    sources: Path, spec: NativeSpec, out: Path, compiler: str = "gcc", glue: Sequence[str] = FMI2_GLUE
) -> Path:
    """The shared library of a staged ``sources/`` folder (linux64 .so, or win64 .dll with mingw)."""
    files = [sources / f"{spec.name}.c", *(sources / n for n in separate_sources(spec, sources, glue))]
    pic = [] if "mingw" in compiler else ["-fPIC", "-fvisibility=hidden"]
    link = list(MINGW_LINK) if "mingw" in compiler else []
    cmd = [compiler, *CFLAGS, *pic, "-shared", f"-I{sources}", *map(str, files), "-o", str(out), *link, "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the native {spec.name} failed:\n{' '.join(cmd)}\n{proc.stderr[-4000:]}")
    return out


def _members_of(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def build_native_fmu(
    spec: NativeSpec, out_dir: Path, parameter_file: Path, generation: Generation = Generation()
) -> Path:
    """Build ``out_dir/<name>.fmu`` from ``parameter_file`` and the ``--set`` values; returns its path."""
    inputs = Inputs(Path(parameter_file), load_parameters(parameter_file), generation)
    with tempfile.TemporaryDirectory(prefix=f"s6d_native_{spec.name}_") as tmp:
        root = Path(tmp) / "fmu"
        resources = root / "resources"
        resources.mkdir(parents=True)
        shutil.copyfile(parameter_file, resources / "stage6dof.toml")
        _prepare_resources(spec, resources, parameter_file)
        slave = _adapter(spec, resources, spec.fixed(inputs))
        sources = root / "sources"
        separate = _stage_sources(spec, inputs, sources)
        (sources / f"{spec.name}_vars.h").write_text(vars_header(spec, slave), encoding="utf-8")
        md = model_description(spec, slave, inputs, separate)
        guid = archive.content_guid(md, _members_of(root))
        (sources / GUID_HEADER).write_text(f'#define S6D_FMU_GUID "{guid}"\n', encoding="utf-8")
        (resources / "fmu_guid.txt").write_text(guid + "\n", encoding="utf-8")
        (root / "modelDescription.xml").write_bytes(archive.set_guid(md, guid))
        targets = [("gcc", root / "binaries" / "linux64" / f"{spec.name}.so")]
        if mingw():
            targets.append((mingw(), root / "binaries" / "win64" / f"{spec.name}.dll"))
        with ThreadPoolExecutor(len(targets)) as pool:  # the compilers in parallel
            for job in [pool.submit(compile_binary, sources, spec, out, cc) for cc, out in targets]:
                job.result()
        return archive.write_fmu(Path(out_dir) / f"{spec.name}.fmu", _members_of(root))


def _prepare_resources(spec: NativeSpec, resources: Path, parameter_file: Path) -> None:
    """What the adapter reads at instantiation besides the parameter file (the PID's gains)."""
    if spec.name == "PID":
        pid_gains_file(resources, parameter_file)
