"""Shared fixtures: the built FMUs (built once per session when missing or stale)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stage6dof.plant_model.conventions import FMU_NAMES
from stage6dof.plant_model.conventions import fmu_dir as fmu_dir_in_use

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = fmu_dir_in_use()
SOURCES = ("plant_model", "controller", "fmus")


def _stale(folder: Path = FMU_DIR) -> bool:
    fmus = [folder / f"{n}.fmu" for n in FMU_NAMES]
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


@pytest.fixture(scope="session")
def native_fmu_dir() -> Path:
    """build/fmus/native with the four native FMUs, rebuilt when a library, adapter or C source is newer."""
    folder = fmu_dir_in_use("native")
    if _stale(folder):
        from stage6dof.fmus.build import build_native

        build_native(folder)
    return folder


@pytest.fixture(scope="session")
def fmi3_fmu_dir() -> Path:
    """build/fmus/fmi3 with the FMI 3.0 FMUs, rebuilt when a library, adapter or C source is newer."""
    folder = fmu_dir_in_use("fmi3")
    if _stale(folder):
        from stage6dof.fmus.build import build_fmi3

        build_fmi3(folder)
    return folder


@pytest.fixture(scope="session")
def native_fmu_dirs(native_fmu_dir, fmi3_fmu_dir) -> dict[str, Path]:
    """{"native": folder, "fmi3": folder} of the native FMI 2.0 and FMI 3.0 FMUs."""
    return {"native": native_fmu_dir, "fmi3": fmi3_fmu_dir}


@pytest.fixture(scope="session")
def fitted_stage(tmp_path_factory):
    """One ``stage6dof model fit`` of a synthetic stage (tests/identification_data.py), shared."""
    from tests.identification_data import fit_synthetic_stage

    return fit_synthetic_stage(tmp_path_factory.mktemp("own-stage"))
