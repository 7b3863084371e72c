"""Provenance of a run (INTERFACES.md §6): seeds, parameter-file hash, FMU GUIDs, versions, commit."""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path
from typing import Any

from ..plant_model.parameters import DEFAULT_PARAMETER_FILE, file_sha256, load_parameters
from .inventory import git_commit

__all__ = ["provenance", "git_commit"]

PACKAGES = ("numpy", "scipy", "osqp", "fmpy", "pythonfmu", "control")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def provenance(seed: int, guids: dict[str, str], parameter_file: Path = DEFAULT_PARAMETER_FILE) -> dict[str, Any]:
    """The provenance block of metrics.json."""
    params = load_parameters(parameter_file)
    return {
        "seed": seed,
        "misalignment_seed": params.sensor.misalignment_seed,
        "parameter_file": str(parameter_file),
        "parameter_file_sha256": file_sha256(parameter_file),
        "fmu_guids": guids,
        "versions": {
            "python": platform.python_version(),
            **{p: _version(p) for p in PACKAGES},
            "stage6dof": _version("stage6dof"),
        },
        "git_commit": git_commit(),
    }
