"""Shared fixtures: the built FMUs (built once per session when missing or stale)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stage6dof.plant_model.conventions import FMU_NAMES
from stage6dof.plant_model.conventions import fmu_dir as fmu_dir_in_use

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = fmu_dir_in_use()
SOURCES = ("plant_model", "controller", "fmus")


def _stale() -> bool:
    fmus = [FMU_DIR / f"{n}.fmu" for n in FMU_NAMES]
    if not all(f.exists() for f in fmus):
        return True
    built = min(f.stat().st_mtime for f in fmus)
    newest = max(
        p.stat().st_mtime
        for s in SOURCES
        for p in (ROOT / s).rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )
    return newest > built


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    """build/fmus with the four FMUs, rebuilt when a library or adapter source is newer."""
    if _stale():
        from stage6dof.fmus.build import build_all

        build_all(FMU_DIR)
    return FMU_DIR


def _fresh(folder: Path, names: tuple[str, ...]) -> bool:
    fmus = [folder / f"{n}.fmu" for n in names]
    if not all(f.exists() for f in fmus):
        return False
    newest = max(
        p.stat().st_mtime
        for s in SOURCES
        for p in (ROOT / s).rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )
    return newest <= min(f.stat().st_mtime for f in fmus)


@pytest.fixture(scope="session")
def native_fmu_dirs(tmp_path_factory) -> dict[str, Path]:
    """{"native": folder, "fmi3": folder} of the native FMI 2.0 and FMI 3.0 FMUs: build/fmus/… when
    newer than every source, else built here (every FMU of fmus.native.NATIVE)."""
    from stage6dof.fmus import native
    from stage6dof.fmus.build import build_fmi3, build_native

    names = tuple(native.NATIVE)
    out = {}
    for kind, build in (("native", build_native), ("fmi3", build_fmi3)):
        folder = fmu_dir_in_use(kind)
        if not _fresh(folder, names):
            folder = tmp_path_factory.mktemp(f"{kind}_fmus")
            build(folder)
        out[kind] = folder
    return out
