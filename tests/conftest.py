"""Shared fixtures: the built FMUs (built once per session when missing or stale)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "build" / "fmus"
FMU_NAMES = ("StagePlant", "DMPC", "PID", "Trajectory")
SOURCES = ("plant_model", "controller", "fmus")


def _stale() -> bool:
    fmus = [FMU_DIR / f"{n}.fmu" for n in FMU_NAMES]
    if not all(f.exists() for f in fmus):
        return True
    built = min(f.stat().st_mtime for f in fmus)
    newest = max(p.stat().st_mtime for s in SOURCES for p in (ROOT / s).rglob("*") if p.is_file()
                 and "__pycache__" not in p.parts)  # fmt: skip
    return newest > built


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    """build/fmus with the four FMUs, rebuilt when a library or adapter source is newer."""
    if _stale():
        from fmus.build import build_all

        build_all(FMU_DIR)
    return FMU_DIR
