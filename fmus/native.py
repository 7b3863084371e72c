"""Build the compiled FMUs: the C twins behind the FMI 2.0 or 3.0 glue, as source and binary FMUs.

One staging-and-compile path (:func:`build_c_fmu`) for every compiled kind of
:mod:`.kinds` (``native``: FMI 2.0, ``fmi3``: FMI 3.0); ``python -m stage6dof.fmus.build
--kind native`` (``make fmus``) writes ``<fmu folder>/native/<Model>.fmu`` for every FMU
of :mod:`.interfaces`. Each holds:

- ``modelDescription.xml`` written from the FMU's interface (:mod:`.md_fmi2`,
  :mod:`.md_fmi3`) — the same names, causalities, units, value references and defaults as
  the Python FMU, so a host swaps one kind for the other without rewiring — with its
  sources and no execution tool; a parameter fixed at generation (:class:`Generation`)
  has min = max = its value;
- ``sources/``: every C file it is made of, flat: the glue (``fmus/c``), the FMI
  standard's headers (from the pinned fmpy, :func:`.binary.fmi_header_dir`), the model
  file (``fmus/c/models``), the algorithms (``plant_model/c``, ``controller/c``), the
  variable table written from the interface (:mod:`.vartable`) and the headers generated
  from the parameter file through the Python libraries (:class:`Hooks`); ``<Model>.c``
  compiles all of them as one translation unit (only the FMI functions are global), so the
  four source FMUs link into one application. The DMPC also lists OSQP's generated C,
  compiled beside it with its symbols renamed (:mod:`.native_osqp`). C99 and libm only;
- the binaries of the kind's platforms (gcc -O2 -ffp-contract=off; with Debian's mingw-w64
  also the Windows DLL);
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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..controller import codegen as dmpc_codegen
from ..controller import codegen_pid_trajectory as pid_traj_codegen
from ..controller.defaults import DMPCDefaults, TrackingDefaults
from ..controller.settings import DMPCSettings
from ..plant_model import codegen as plant_codegen
from ..plant_model.conventions import VERSION
from ..plant_model.parameters import StageParameters, load_parameters, parse_overrides
from . import archive, binary, fmi3, md_fmi2, md_fmi3, native_osqp
from .interfaces import Context, Interface, interface
from .kinds import Kind, kind
from .pid_gains import pid_gains_file
from .vartable import c_text, vars_header

__all__ = [
    "Hooks",
    "HOOKS",
    "Generation",
    "Inputs",
    "parse_settings",
    "build_c_fmu",
    "build_native_fmu",
    "build_fmi3_fmu",
    "generated_interface",
    "mingw",
    "CFLAGS",
    "SET_COMMAND",
    "dmpc_generation",
    "check_generation",
]

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
GLUE = PACKAGE_ROOT / "fmus" / "c"
MODELS = GLUE / "models"
PLANT_C = PACKAGE_ROOT / "plant_model" / "c"
CONTROLLER_C = PACKAGE_ROOT / "controller" / "c"
PARAMETER_FILE = "stage6dof.toml"
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror")
GUID_HEADER = "s6d_fmu_guid.h"
# What the native FMUs' messages tell the user to run (followed by NAME=VALUE …).
SET_COMMAND = "python -m stage6dof.fmus.build --kind native --out DIR --set"
# A native class's hooks and its value table (fmus/c/s6d_native.h), first after the model file.
NATIVE_CLASS_GLUE = ("s6d_native.c", "s6d_vartable.c")
GLUE_HEADERS = ("s6d_mem.h", "s6d_native.h", "s6d_vartable.h", "s6d_state.h", "s6d_glue.h", "s6d_model.h")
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
    resources: Path | None = None  # the FMU's resources folder being staged (start values may read it)

    @property
    def context(self) -> Context:
        """What the interface's start values are computed from."""
        return Context(self.params, self.resources or self.parameter_file.parent, self.parameter_file)

    def with_resources(self, resources: Path) -> Inputs:
        return replace(self, resources=resources, parameter_file=resources / PARAMETER_FILE)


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
    interface's limits (a parameter_overrides text as the parameter file is checked).
    """
    try:
        dmpc_generation(inputs)
        dmpc = interface("DMPC")
        for name, value in HOOKS["DMPC"].fixed(inputs).items():
            dmpc.variable(name).check(value)  # the interface's limits, its message
    except ValueError as exc:
        raise ValueError(f"--set: the native DMPC cannot be generated: {exc}") from None


# --------------------------------------------------------------------------------------
# what each FMU's native build generates (FMUs without hooks: nothing)


@dataclass(frozen=True)
class Hooks:
    """What one FMU's native build generates besides the interface's tables."""

    generate: Callable[[Path, Inputs], None] = field(default=lambda out, inputs: None)  # into sources/
    # parameters fixed at generation: name → value (start; min = max for numbers)
    fixed: Callable[[Inputs], dict[str, Any]] = field(default=lambda inputs: {})
    # other maxima of the model description than the interface's (compiled limits)
    maxima: Callable[[Inputs], dict[str, Any]] = field(default=lambda inputs: {})
    # what the FMU reads at instantiation besides the parameter file (into resources/)
    resources: Callable[[Path, Path], None] = field(default=lambda resources, parameter_file: None)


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
        f"#define S6D_DMPC_FMU_OVERRIDES {c_text(text)}",
        f"#define S6D_DMPC_FMU_SET_COMMAND {c_text(SET_COMMAND)}",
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
    return {
        "preview_samples": dmpc_generation(inputs)[1].preview_samples,
        "learning_period": TrackingDefaults.of(inputs.params).learning_period_max,  # the compiled memory
    }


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


HOOKS: dict[str, Hooks] = {
    "StagePlant": Hooks(_plant_generate),
    "DMPC": Hooks(_dmpc_generate, _dmpc_fixed, _dmpc_maxima),
    "PID": Hooks(_pid_generate, resources=lambda res, file: pid_gains_file(res, file) and None),
    "Trajectory": Hooks(_trajectory_generate),
}


def hooks(fmu: Interface) -> Hooks:
    """The native build's hooks of ``fmu`` (none: an FMU that generates nothing)."""
    return HOOKS.get(fmu.name, Hooks())


def generated_interface(fmu: Interface, inputs: Inputs, profile: Kind) -> Interface:
    """The interface as this build fixes it (docs/fmus/README.md §2): ``--set`` values fixed, compiled maxima."""
    if not profile.fixes_at_generation:
        return fmu
    h = hooks(fmu)
    return fmu.generated(h.fixed(inputs), h.maxima(inputs), f"fixed in this native FMU: {SET_COMMAND}")


# --------------------------------------------------------------------------------------
# sources, binaries, archive: one path for every compiled kind (fmus/kinds.py)


def model_glue(fmu: Interface) -> tuple[str, ...]:
    """The glue between the model file and the FMI functions, in the unity file's order: a native
    class's hooks and value table (``c_model = "native"``), then the state container and what the
    FMI 2.0 and 3.0 glues share and the instance's memory (docs/realtime.md §2); a model implementing
    ``s6d_model.h`` itself needs the last three only."""
    return (*(NATIVE_CLASS_GLUE if fmu.c_model == "native" else ()), "s6d_state.c", "s6d_glue.c", "s6d_mem.c")


def unity_glue(fmu: Interface, profile: Kind) -> tuple[str, ...]:
    """What ends the unity file: the kind's FMI glue (FMI 3.0: the generated value-reference map first)."""
    if profile.fmi_version == "3.0":
        return (f"{fmu.name}_fmi3_map.h", *(g for g in profile.glue if g.endswith(".c")))
    return tuple(g for g in profile.glue if g.endswith(".c"))


def _unity_names(fmu: Interface, profile: Kind) -> list[str]:
    algorithms = [p.name for p in fmu.algorithms]
    return [fmu.model_file, *model_glue(fmu), "s6d_format.c", *algorithms, *unity_glue(fmu, profile)]


def unity_source(fmu: Interface, profile: Kind, prelude: Sequence[str] = ()) -> str:
    """``<Model>.c``: the GUID, then ``prelude`` headers, then every source of ours, ending with the kind's glue."""
    lines = [
        f"/* {fmu.name}: every source of this FMU in one translation unit (written by stage6dof). */",
        "#define S6D_UNITY 1",
        f'#include "{GUID_HEADER}"',
        *(f'#include "{n}"' for n in prelude),
        *(f'#include "{n}"' for n in _unity_names(fmu, profile)),
        "",
    ]
    return "\n".join(lines)


def separate_sources(fmu: Interface, profile: Kind, sources: Path) -> list[str]:
    """Sources compiled on their own beside the unity file: every .c it does not include (the DMPC's OSQP)."""
    unity = {f"{fmu.name}.c", *_unity_names(fmu, profile)}
    return sorted(p.name for p in sources.glob("*.c") if p.name not in unity)


# The lines around a source the unity file includes (docs/realtime.md §4).
_PART_BEGIN = (
    "/* stage6dof: a part of {model}.c, which compiles every source of this FMU as one translation\n"
    " * unit (S6D_UNITY); compiled on its own it is empty: every .c of sources/ compiled as a set\n"
    " * builds the FMU. */\n"
    "#ifdef S6D_UNITY\n"
)
_PART_END = "\n#else\ntypedef int s6d_part_of_unity; /* ISO C: no empty translation unit */\n#endif /* S6D_UNITY */\n"
_SAME_BITS = '#include "s6d_fp.h" /* stage6dof: no fused multiply-add, no x87 (docs/realtime.md §5) */\n'


def seal_sources(fmu: Interface, profile: Kind, sources: Path) -> None:
    """``sources/`` as a plain set (docs/realtime.md §4, §5): each source the unity file includes
    is empty on its own; each source compiled beside it starts with the same-bits header.
    Sealing twice changes nothing."""
    for name in _unity_names(fmu, profile):
        path = sources / name
        text = path.read_text(encoding="utf-8") if path.suffix == ".c" else ""
        if text and not text.startswith("/* stage6dof: a part of"):
            path.write_text(_PART_BEGIN.format(model=fmu.name) + text + _PART_END, encoding="utf-8")
    for name in separate_sources(fmu, profile, sources):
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


def _stage_sources(fmu: Interface, profile: Kind, inputs: Inputs, sources: Path) -> None:
    """``sources/``: the glue, the FMI headers, the model file, the algorithms and what the hooks generate."""
    sources.mkdir(parents=True)
    glue = [g for g in (*model_glue(fmu), *profile.glue) if not g.startswith(f"{fmu.name}_")]
    for name in (*glue, *GLUE_HEADERS):
        shutil.copyfile(GLUE / name, sources / name)
    for name in profile.fmi_headers:
        shutil.copyfile(binary.fmi_header_dir() / name, sources / name)
    shutil.copyfile((fmu.model_dir or MODELS) / fmu.model_file, sources / fmu.model_file)
    for path in (*COMMON, *fmu.algorithms, *_headers_of(fmu.algorithms)):
        shutil.copyfile(path, sources / path.name)
    hooks(fmu).generate(sources, inputs)
    (sources / f"{fmu.name}.c").write_text(unity_source(fmu, profile, unity_prelude(sources)), encoding="utf-8")
    seal_sources(fmu, profile, sources)


def mingw() -> str | None:
    """Debian's mingw-w64 C compiler for win64 binaries, if installed."""
    return shutil.which("x86_64-w64-mingw32-gcc")


def compile_binary(sources: Path, fmu: Interface, profile: Kind, out: Path, compiler: str = "gcc") -> Path:
    """The shared library of a staged ``sources/`` folder (linux .so, or windows .dll with mingw)."""
    files = [sources / f"{fmu.name}.c", *(sources / n for n in separate_sources(fmu, profile, sources))]
    pic = [] if "mingw" in compiler else ["-fPIC", "-fvisibility=hidden"]
    link = list(MINGW_LINK) if "mingw" in compiler else []
    cmd = [compiler, *CFLAGS, *pic, "-shared", f"-I{sources}", *map(str, files), "-o", str(out), *link, "-lm"]
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the {profile.name} {fmu.name} failed:\n{' '.join(cmd)}\n{proc.stderr[-4000:]}")
    return out


def _members_of(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _targets(fmu: Interface, profile: Kind, root: Path) -> list[tuple[str, Path]]:
    """(compiler, binary path) of every platform of the kind whose compiler is here."""
    suffix = {"gcc": "so", "mingw": "dll"}
    compilers = {"gcc": "gcc", "mingw": mingw()}
    return [
        (compilers[cc], root / "binaries" / folder / f"{fmu.name}.{suffix[cc]}")
        for cc, folder in profile.platforms
        if compilers[cc]
    ]


def model_description(fmu: Interface, profile: Kind, inputs: Inputs, starts: Sequence[Any], separate: Sequence[str]):
    """The kind's model description (no GUID yet) and, for FMI 3.0, its variables."""
    step = fmu.step_size(inputs.context, starts)
    tool = f"stage6dof {VERSION} {profile.generation_tool}"
    if profile.fmi_version == "3.0":
        return md_fmi3.model_description(fmu, starts, step, tool)
    flavour = md_fmi2.Flavour(tool, needs_execution_tool=False, source_files=(f"{fmu.name}.c", *separate))
    return md_fmi2.model_description(fmu, starts, step, flavour), None


def build_c_fmu(
    fmu: Interface, profile: Kind, out_dir: Path, parameter_file: Path, generation: Generation = Generation()
) -> Path:
    """Build ``out_dir/<name>.fmu`` of a compiled kind from ``parameter_file`` and the ``--set`` values."""
    inputs = Inputs(Path(parameter_file), load_parameters(parameter_file), generation)
    with tempfile.TemporaryDirectory(prefix=f"s6d_{profile.name}_{fmu.name}_") as tmp:
        root = Path(tmp) / "fmu"
        resources, sources = root / "resources", root / "sources"
        resources.mkdir(parents=True)
        shutil.copyfile(parameter_file, resources / PARAMETER_FILE)
        hooks(fmu).resources(resources, Path(parameter_file))
        made = generated_interface(fmu, inputs, profile)
        inputs = inputs.with_resources(resources)
        starts = made.starts(inputs.context)
        _stage_sources(made, profile, inputs, sources)
        (sources / f"{fmu.name}_vars.h").write_text(vars_header(made, starts), encoding="utf-8")
        separate = separate_sources(made, profile, sources)
        md, variables = model_description(made, profile, inputs, starts, separate)
        if variables is not None:
            fmi3.stage_fmi3_sources(made, sources, variables, separate)
        guid = archive.content_guid(md, _members_of(root))
        (sources / GUID_HEADER).write_text(f'#define S6D_FMU_GUID "{guid}"\n', encoding="utf-8")
        (resources / "fmu_guid.txt").write_text(guid + "\n", encoding="utf-8")
        (root / "modelDescription.xml").write_bytes(archive.set_guid(md, guid, profile.token_attribute))
        with ThreadPoolExecutor(2) as pool:  # the compilers in parallel
            targets = _targets(fmu, profile, root)
            for job in [pool.submit(compile_binary, sources, made, profile, out, cc) for cc, out in targets]:
                job.result()
        return archive.write_fmu(Path(out_dir) / f"{fmu.name}.fmu", _members_of(root))


def build_native_fmu(
    fmu: Interface | str, out_dir: Path, parameter_file: Path, generation: Generation = Generation()
) -> Path:
    """The native FMI 2.0 FMU of ``fmu`` (an interface or an FMU name)."""
    spec = interface(fmu) if isinstance(fmu, str) else fmu
    return build_c_fmu(spec, kind("native"), out_dir, parameter_file, generation)


def build_fmi3_fmu(
    fmu: Interface | str, out_dir: Path, parameter_file: Path, generation: Generation | None = None
) -> Path:
    """The FMI 3.0 FMU of ``fmu`` (an interface or an FMU name)."""
    spec = interface(fmu) if isinstance(fmu, str) else fmu
    return build_c_fmu(spec, kind("fmi3"), out_dir, parameter_file, generation or Generation())
