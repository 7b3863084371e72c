"""Build the FMUs: ``python -m stage6dof.fmus.build [--out DIR] [--params FILE]`` (``make fmus``, ``stage6dof build``).

With ``--params FILE`` every FMU kind is built from that parameter file (carried in each
FMU's ``resources/stage6dof.toml``, so the FMUs carry its SHA-256) into
``<FMU folder>-<first 8 hex digits of its SHA-256>`` beside the default FMU folder
(:func:`parameter_fmu_dir`; ``build/fmus-1a2b3c4d`` in a checkout): the default FMUs stay
untouched.
For each Python FMU: stage the project's packages (``plant_model``, ``controller``, the
adapters and the interfaces) verbatim under the versioned package name ``stage6dof_v0_1_0`` — they import
each other relatively, so no source text is rewritten; FMUs loaded into one interpreter
share one ``sys.modules`` (docs/toolchain.md) — write the slave module that names the
adapter, let pythonfmu write the model description and the resources, then make the
archive reproducible (:mod:`.archive`: GUID from the content, fixed zip metadata) and put
our own FMI 2.0 binary, which carries that GUID, in place of pythonfmu's linux64 one
(``fmus/c``; docs/toolchain.md says why). pythonfmu's win64 binary is left out: it has none of
our binary's guarantees (state machine, GUID check, clean teardown).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from ..plant_model.conventions import FMU_PACKAGE, VERSION, fmu_dir, fmu_dir_origin
from ..plant_model.parameters import DEFAULT_PARAMETER_FILE, ParameterError, file_sha256, load_parameters
from . import archive, binary, md_fmi2
from .interfaces import Context, Interface, interfaces
from .kinds import BUILD_CHOICES, C_KINDS, KINDS, kind
from .pid_gains import pid_gains_file

__all__ = [
    "FmuSpec",
    "python_specs",
    "build_compiled",
    "build_fmu",
    "build_all",
    "build_native",
    "build_fmi3",
    "build_kinds",
    "parameter_fmu_dir",
    "main",
]

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
RUNTIME_REQUIREMENTS = ("numpy", "scipy", "osqp")
PARAMETER_FILE_NAME = "stage6dof.toml"

# Not carried by the Python FMUs: the C twins (the native FMUs'), the fit of a user's stage
# (an offline tool that no slave imports).
_SKIP_PARTS = {"__pycache__", "c", "identification"}
_SKIP_SUFFIXES = {".pyc", ".so"}

# The FMU's slave module. Every FMU carries an identical copy of the package; the first
# FMU loaded in a process puts it into sys.modules, and its resources folder may be gone
# (an importer removes it with the instance) when a second FMU imports a submodule that
# was not loaded yet. So each FMU's entry adds its own copy to the search path of every
# already-imported package of the project (and of pythonfmu): identical code, found.
ENTRY_TEMPLATE = '''"""{name} FMU entry point (written by stage6dof's FMU build)."""
import importlib
import pathlib
import sys


def _share_packages(here: pathlib.Path) -> None:
    for name, module in list(sys.modules.items()):
        root = name.split(".")[0]
        path = getattr(module, "__path__", None)
        if root in ("{package}", "pythonfmu") and path is not None:
            mine = str(here.joinpath(*name.split(".")))
            if mine not in path:
                path.insert(0, mine)
    importlib.invalidate_caches()


_share_packages(pathlib.Path(__file__).resolve().parent)

from {package}.{module} import {name}  # noqa: E402,F401
'''


@dataclass(frozen=True)
class FmuSpec:
    """One Python FMU: its model identifier, the adapter module (inside the package), its options.

    ``interface``: the FMU's interface (its model description is written from it,
    :mod:`.md_fmi2`); None for the benchmarks' trivial slaves (pythonfmu writes theirs).
    """

    name: str
    module: str
    variable_step: bool
    # more modules staged into the package: (path inside it, source file); the benchmarks'
    # trivial slaves use this to be built exactly like our FMUs
    extra_modules: tuple[tuple[str, Path], ...] = ()
    interface: Interface | None = None

    @classmethod
    def of(cls, fmu: Interface) -> FmuSpec:
        """The Python FMU of an interface with an adapter."""
        if fmu.adapter is None:
            raise ValueError(f"{fmu.name} has no Python adapter: it is not built as a Python FMU")
        return cls(fmu.name, f"fmus.adapters.{fmu.adapter[0]}", fmu.variable_step, interface=fmu)


def python_specs() -> tuple[FmuSpec, ...]:
    """Every FMU of ours that has the Python kind, in FMU_NAMES order."""
    return tuple(FmuSpec.of(f) for f in interfaces() if "python" in f.kinds)


def _copy_tree(src: Path, dst: Path) -> None:
    for path in sorted(src.rglob("*")):
        rel = path.relative_to(src)
        if _SKIP_PARTS.intersection(rel.parts) or path.suffix in _SKIP_SUFFIXES or path.is_dir():
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, target)


def stage_packages(staging: Path, extra_modules: tuple[tuple[str, Path], ...] = ()) -> Path:
    """``staging/stage6dof_v…`` with plant_model, controller and the adapters; returns it."""
    pkg = staging / FMU_PACKAGE
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(f'"""stage6dof {VERSION}, as carried inside an FMU."""\n', encoding="utf-8")
    for lib in ("plant_model", "controller"):
        _copy_tree(PACKAGE_ROOT / lib, pkg / lib)
    (pkg / "fmus").mkdir()
    (pkg / "fmus" / "__init__.py").write_text('"""The adapters, as carried inside an FMU."""\n', encoding="utf-8")
    for part in ("adapters", "interfaces"):
        _copy_tree(PACKAGE_ROOT / "fmus" / part, pkg / "fmus" / part)
    for rel, src in extra_modules:
        target = pkg / rel
        for folder in reversed(target.relative_to(pkg).parents[:-1]):
            (pkg / folder).mkdir(exist_ok=True)
            (pkg / folder / "__init__.py").touch()
        shutil.copyfile(src, target)
    return pkg


def requirements_text() -> str:
    """Pinned Python packages the host must provide (``resources/requirements.txt``)."""
    lines = [f"{name}=={metadata.version(name)}" for name in RUNTIME_REQUIREMENTS]
    return "# Python packages the FMU's host interpreter must provide\n" + "\n".join(lines) + "\n"


def _pythonfmu_build(spec: FmuSpec, staging: Path, parameter_file: Path) -> dict[str, bytes]:
    """pythonfmu's FMU of ``spec`` as zip members (its model description and resources)."""
    from pythonfmu.builder import FmuBuilder

    lib = staging / "lib"
    pkg = stage_packages(lib, spec.extra_modules)
    script = lib / f"{FMU_PACKAGE}_{spec.name.lower()}.py"
    script.write_text(ENTRY_TEMPLATE.format(name=spec.name, package=FMU_PACKAGE, module=spec.module), encoding="utf-8")
    param_copy = lib / PARAMETER_FILE_NAME
    shutil.copyfile(parameter_file, param_copy)
    req = lib / "requirements.txt"
    req.write_text(requirements_text(), encoding="utf-8")
    extra = [pid_gains_file(lib, parameter_file)] if spec.name == "PID" else []
    try:
        fmu = FmuBuilder.build_FMU(
            script,
            dest=staging / f"{spec.name}.fmu",
            project_files=[pkg, param_copy, req, *extra],
            canGetAndSetFMUstate=True,
            canSerializeFMUstate=True,
            canHandleVariableCommunicationStepSize=spec.variable_step,
        )
    finally:
        # The staged package lives in this temporary folder: forget it before the next build.
        for name in [m for m in sys.modules if m == script.stem or m.split(".")[0] == FMU_PACKAGE]:
            del sys.modules[name]
        sys.path[:] = [p for p in sys.path if p != str(script.parent)]
    return archive.read_members(Path(fmu))


def build_fmu(
    spec: FmuSpec, out_dir: Path, use_our_binary: bool = True, parameter_file: Path = DEFAULT_PARAMETER_FILE
) -> Path:
    """Build one Python FMU into ``out_dir``; returns the ``.fmu`` path."""
    with tempfile.TemporaryDirectory(prefix=f"s6d_{spec.name}_") as tmp:
        members = _pythonfmu_build(spec, Path(tmp), Path(parameter_file))
    linux = f"binaries/linux64/{spec.name}.so"
    members = {k: v for k, v in members.items() if not k.startswith("binaries/") or k == linux}
    if not use_our_binary:  # pythonfmu's own binaries, for the benchmarks only
        return archive.write_fmu(Path(out_dir) / f"{spec.name}.fmu", members)
    if spec.interface is not None:
        members["modelDescription.xml"] = python_model_description(spec.interface, Path(parameter_file))
    md = members["modelDescription.xml"]
    guid = archive.content_guid(md, members, binary.source_bytes())
    members["modelDescription.xml"] = archive.set_guid(md, guid)
    members[f"resources/{binary.GUID_FILE}"] = (guid + "\n").encode()
    with tempfile.TemporaryDirectory() as tmp:
        so = binary.build_binary(Path(tmp) / f"{spec.name}.so", guid=guid)
        members[linux] = so.read_bytes()
    return archive.write_fmu(Path(out_dir) / f"{spec.name}.fmu", members)


def python_model_description(fmu: Interface, parameter_file: Path) -> bytes:
    """The Python FMU's FMI 2.0 model description, from its interface and the parameter file it carries."""
    with tempfile.TemporaryDirectory(prefix=f"s6d_{fmu.name}_md_") as tmp:
        resources = Path(tmp)
        shutil.copyfile(parameter_file, resources / PARAMETER_FILE_NAME)
        if fmu.name == "PID":
            pid_gains_file(resources, parameter_file)
        ctx = Context(load_parameters(parameter_file), resources, resources / PARAMETER_FILE_NAME)
        starts = fmu.starts(ctx)
        profile = kind("python")
        tool = f"stage6dof {VERSION} {profile.generation_tool}"
        return md_fmi2.model_description(fmu, starts, fmu.step_size(ctx, starts), md_fmi2.Flavour(tool, True))


def build_all(
    out_dir: Path | None = None, use_our_binary: bool = True, parameter_file: Path = DEFAULT_PARAMETER_FILE
) -> list[Path]:
    """Build every Python FMU (:func:`python_specs`) into ``out_dir`` (default: :func:`fmu_dir`)."""
    out = Path(out_dir) if out_dir is not None else fmu_dir()
    return [build_fmu(spec, out, use_our_binary, parameter_file) for spec in python_specs()]


def build_compiled(
    kind_name: str,
    out_dir: Path | None = None,
    parameter_file: Path = DEFAULT_PARAMETER_FILE,
    settings: Sequence[str] = (),
    fmus: Sequence[Interface] | None = None,
) -> list[Path]:
    """Build the FMUs of a compiled kind (native, fmi3; :mod:`.kinds`) into ``out_dir`` (default: its FMU folder).

    ``settings``: ``NAME=VALUE`` items of ``--set``, what the native FMUs fix at generation
    (:func:`native.parse_settings`; the fmus/native.py docstring lists them). ``fmus``:
    the interfaces to build (default: every FMU of ours that has this kind).
    """
    from . import native

    profile = kind(kind_name)
    generation = native.parse_settings(settings)
    native.check_generation(native.Inputs(Path(parameter_file), load_parameters(parameter_file), generation))
    out = Path(out_dir) if out_dir is not None else fmu_dir(kind_name)
    todo = [f for f in (fmus if fmus is not None else interfaces()) if kind_name in f.kinds]
    # Two at a time: the PID's margins search (Python, ~35 s) runs while the others compile.
    first = sorted(todo, key=lambda f: f.name != "PID")
    with ThreadPoolExecutor(2) as pool:
        jobs = {
            f.name: pool.submit(native.build_c_fmu, f, profile, out, Path(parameter_file), generation) for f in first
        }
        return [jobs[f.name].result() for f in todo]


def build_native(
    out_dir: Path | None = None, parameter_file: Path = DEFAULT_PARAMETER_FILE, settings: Sequence[str] = ()
) -> list[Path]:
    """Every native FMU (:func:`build_compiled` of kind native)."""
    return build_compiled("native", out_dir, parameter_file, settings)


def build_fmi3(
    out_dir: Path | None = None, parameter_file: Path = DEFAULT_PARAMETER_FILE, settings: Sequence[str] = ()
) -> list[Path]:
    """Every FMI 3.0 FMU (:func:`build_compiled` of kind fmi3)."""
    return build_compiled("fmi3", out_dir, parameter_file, settings)


def parameter_fmu_dir(parameter_file: Path) -> Path:
    """``<default FMU folder>-<sha8>``: where the FMUs built from ``parameter_file`` go (module docstring)."""
    base = fmu_dir_origin()[0]
    return base.with_name(f"{base.name}-{file_sha256(parameter_file)[:8]}")


def build_kinds(
    out: Path | None,
    kind_name: str = "all",
    parameter_file: Path | None = None,
    use_our_binary: bool = True,
    settings: Sequence[str] = (),
) -> list[Path]:
    """Build the FMUs of ``kind`` (all, python, native, fmi3) from ``parameter_file`` (default: the
    shipped one); ``settings``: the native kinds' ``--set`` items.

    ``out`` None: the default FMU folder, or :func:`parameter_fmu_dir` for another parameter file.
    """
    file = Path(parameter_file) if parameter_file is not None else DEFAULT_PARAMETER_FILE
    load_parameters(file)  # refused here, naming the entry, before anything is built
    if out is None and parameter_file is not None:
        out = parameter_fmu_dir(file)
    paths = []
    for profile in KINDS.values():
        if kind_name not in ("all", profile.name):
            continue
        if not profile.compiled:
            paths += build_all(out, use_our_binary=use_our_binary, parameter_file=file)
        else:
            folder = out / profile.folder if out else None
            paths += build_compiled(profile.name, folder, parameter_file=file, settings=settings)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stage6dof.fmus.build", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: stage6dof where)")
    parser.add_argument("--kind", choices=BUILD_CHOICES, default="all", help="which FMUs (default all)")
    parser.add_argument(
        "--params", type=Path, default=None, help="parameter file (default: the shipped one) → <FMU folder>-<sha8>"
    )
    parser.add_argument(
        "--pythonfmu-binary", action="store_true", help="keep pythonfmu's own binaries (for benchmarks only)"
    )
    parser.add_argument(
        "--set",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME=VALUE",
        help="with --kind native or fmi3: what the native FMUs fix at generation — Np, Nc, loop_delay_samples, "
        "sample_time, preview_samples_max, parameter_overrides (DMPC: fixed; PID: added to its margins-gains grid)",
    )
    args = parser.parse_args(argv)
    if args.set and args.kind not in C_KINDS:
        parser.error("--set applies to the native FMUs: use it with --kind native or --kind fmi3")
    file = Path(args.params) if args.params is not None else DEFAULT_PARAMETER_FILE
    try:  # a bad parameter file, --set item or value: one line, no traceback, before anything is built
        params = load_parameters(file)
        if args.set:
            from . import native

            native.check_generation(native.Inputs(file, params, native.parse_settings(args.set)))
    except (ParameterError, ValueError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    paths = build_kinds(args.out, args.kind, args.params, not args.pythonfmu_binary, args.set)
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
