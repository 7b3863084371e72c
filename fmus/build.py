"""Build the four FMUs: ``python -m fmus.build [--out DIR]`` (``make fmus``).

For each FMU: stage the project's libraries under a package name carrying the project's
prefix and version (``stage6dof_v0_1_0``: FMUs loaded into one interpreter share one
``sys.modules``, TOOLCHAIN.md), write a one-line slave module, let pythonfmu write the
model description and the resources, then put our own FMI 2.0 binary in place of
pythonfmu's ``binaries/linux64/<id>.so`` (fmus/c/pyfmi2.c; TOOLCHAIN.md says why).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VERSION = "0.1.0"
PACKAGE = "stage6dof_v" + VERSION.replace(".", "_")
LIBRARIES = ("plant_model", "controller")
DEFAULT_OUT = ROOT / "build" / "fmus"
RUNTIME_REQUIREMENTS = ("numpy", "scipy", "osqp")

_IMPORT = re.compile(r"^(\s*)from (plant_model|controller|fmus)(\b)", re.MULTILINE)
_BARE_IMPORT = re.compile(r"^\s*import (plant_model|controller|fmus)\b", re.MULTILINE)


# The FMU's slave module. Every FMU carries an identical copy of the package; the first
# FMU loaded in a process puts it into sys.modules, and its resources folder may be gone
# (an importer removes it with the instance) when a second FMU imports a submodule that
# was not loaded yet. So each FMU's entry adds its own copy to the search path of every
# already-imported package of the project (and of pythonfmu): identical code, found.
ENTRY_TEMPLATE = '''"""{name} FMU entry point (written by fmus/build.py)."""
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
    """One FMU: its model identifier, the adapter module and class, its build options."""

    name: str
    module: str
    variable_step: bool


FMUS: tuple[FmuSpec, ...] = (
    FmuSpec("StagePlant", "fmus.adapters.stage_plant", True),
    FmuSpec("DMPC", "fmus.adapters.controllers", False),
    FmuSpec("PID", "fmus.adapters.controllers", False),
    FmuSpec("Trajectory", "fmus.adapters.trajectory", False),
)


def rewrite_imports(source: str, origin: str = "<source>") -> str:
    """``from plant_model…`` → ``from stage6dof_v0_1_0.plant_model…`` (and controller, fmus)."""
    if _BARE_IMPORT.search(source):
        raise RuntimeError(f"{origin}: use 'from … import …' for project modules (the FMU build rewrites those)")
    return _IMPORT.sub(rf"\1from {PACKAGE}.\2\3", source)


def _copy_package(src: Path, dst: Path) -> None:
    for path in sorted(src.rglob("*")):
        if "__pycache__" in path.parts or path.suffix in (".pyc", ".so"):
            continue
        target = dst / path.relative_to(src)
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
        elif path.suffix == ".py":
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(rewrite_imports(path.read_text(encoding="utf-8"), str(path)), encoding="utf-8")
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)


def stage_libraries(staging: Path) -> Path:
    """The prefixed package with plant_model, controller and the adapters; returns its folder."""
    pkg = staging / PACKAGE
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(f'"""stage6dof {VERSION}, as carried inside an FMU."""\n', encoding="utf-8")
    for lib in LIBRARIES:
        _copy_package(ROOT / lib, pkg / lib)
    (pkg / "fmus").mkdir()
    (pkg / "fmus" / "__init__.py").write_text("", encoding="utf-8")
    _copy_package(ROOT / "fmus" / "adapters", pkg / "fmus" / "adapters")
    return pkg


def requirements_text() -> str:
    """Pinned Python packages the host must provide (``resources/requirements.txt``)."""
    lines = [f"{name}=={metadata.version(name)}" for name in RUNTIME_REQUIREMENTS]
    return "# Python packages the FMU's host interpreter must provide\n" + "\n".join(lines) + "\n"


def pid_gains_file(folder: Path) -> Path:
    """The margins-rule PID gains of the nominal loop (delay 0), computed once at build time."""
    from controller.pid import PID
    from controller.settings import PIDSettings
    from fmus.adapters.controllers import PID_GAINS_FILE
    from plant_model.parameters import DEFAULT_PARAMETER_FILE, file_sha256, load_parameters

    params = load_parameters()
    pid = PID(params, PIDSettings.from_parameters(params))
    path = folder / PID_GAINS_FILE
    path.write_text(json.dumps({
        "parameter_file_sha256": file_sha256(DEFAULT_PARAMETER_FILE),
        "sample_time": params.sample_time, "loop_delay_samples": 0, "tuning": "margins",
        "k_i": [float(k) for k in pid.k_i],
    }, indent=2) + "\n", encoding="utf-8")  # fmt: skip
    return path


def build_fmu(spec: FmuSpec, out_dir: Path, use_our_binary: bool = True) -> Path:
    """Build one FMU into ``out_dir``; returns the ``.fmu`` path."""
    from pythonfmu.builder import FmuBuilder

    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"s6d_{spec.name}_") as tmp:
        staging = Path(tmp)
        pkg = stage_libraries(staging / "lib")
        script = staging / "lib" / f"{PACKAGE}_{spec.name.lower()}.py"
        script.write_text(ENTRY_TEMPLATE.format(name=spec.name, package=PACKAGE, module=spec.module), encoding="utf-8")
        param_file = staging / "lib" / "stage6dof.toml"
        shutil.copy2(ROOT / "plant_model" / "data" / "stage6dof.toml", param_file)
        req = staging / "lib" / "requirements.txt"
        req.write_text(requirements_text(), encoding="utf-8")
        extra = [pid_gains_file(staging / "lib")] if spec.name == "PID" else []
        fmu = FmuBuilder.build_FMU(
            script,
            dest=out_dir / f"{spec.name}.fmu",
            project_files=[pkg, param_file, req, *extra],
            canGetAndSetFMUstate=True,
            canSerializeFMUstate=True,
            canHandleVariableCommunicationStepSize=spec.variable_step,
        )
        # The staged package lives in this temporary folder: forget it before the next build.
        for name in [m for m in sys.modules if m == script.stem or m.split(".")[0] == PACKAGE]:
            del sys.modules[name]
        sys.path[:] = [p for p in sys.path if p != str(script.parent)]
    if use_our_binary:
        from fmus.binary import replace_binary

        replace_binary(Path(fmu), spec.name)
    return Path(fmu)


def build_all(out_dir: Path = DEFAULT_OUT, use_our_binary: bool = True) -> list[Path]:
    """Build every FMU of :data:`FMUS`."""
    return [build_fmu(spec, out_dir, use_our_binary) for spec in FMUS]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fmus.build", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default build/fmus)")
    parser.add_argument(
        "--pythonfmu-binary", action="store_true", help="keep pythonfmu's own binary (for benchmarks only)"
    )
    args = parser.parse_args(argv)
    for path in build_all(args.out, use_our_binary=not args.pythonfmu_binary):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
