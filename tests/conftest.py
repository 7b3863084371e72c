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


@pytest.fixture(scope="session")
def fitted_stage(tmp_path_factory):
    """One ``stage6dof model fit`` of a synthetic stage (tests/identification_data.py), shared."""
    from tests.identification_data import fit_synthetic_stage

    return fit_synthetic_stage(tmp_path_factory.mktemp("own-stage"))
