"""Provenance of a run (docs/interfaces.md §6): seeds, parameter-file hash, FMU GUIDs, versions, commit.

Besides the parameter file the run scores against, the SHA-256 of the parameter file each
FMU carries (``resources/stage6dof.toml``, read from the archive): FMUs built from another
file (``stage6dof build --params``) score against the wrong references and design model
unless the run reads the same file; :func:`parameter_file_warning` says so in one line.
"""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path
from typing import Any

from ..plant_model.parameters import DEFAULT_PARAMETER_FILE, file_sha256, load_parameters
from .inventory import fmu_parameter_sha256, git_commit

__all__ = ["provenance", "git_commit", "parameter_file_warning"]

PACKAGES = ("numpy", "scipy", "osqp", "fmpy", "pythonfmu", "control")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def provenance(
    seed: int,
    guids: dict[str, str],
    parameter_file: Path = DEFAULT_PARAMETER_FILE,
    fmus: dict[str, Path] | None = None,
) -> dict[str, Any]:
    """The provenance block of metrics.json; ``fmus``: component → FMU file (their parameter files' SHA-256)."""
    params = load_parameters(parameter_file)
    return {
        "seed": seed,
        "misalignment_seed": params.sensor.misalignment_seed,
        "parameter_file": str(parameter_file),
        "parameter_file_sha256": file_sha256(parameter_file),
        "fmu_guids": guids,
        "fmu_parameter_file_sha256": {name: fmu_parameter_sha256(path) for name, path in (fmus or {}).items()},
        "versions": {
            "python": platform.python_version(),
            **{p: _version(p) for p in PACKAGES},
            "stage6dof": _version("stage6dof"),
        },
        "git_commit": git_commit(),
    }


def parameter_file_warning(prov: dict[str, Any]) -> str | None:
    """One line when an FMU carries another parameter file than the one the run scores against, else None."""
    mine = prov.get("parameter_file_sha256")
    other = {c: sha for c, sha in (prov.get("fmu_parameter_file_sha256") or {}).items() if sha and sha != mine}
    if not other:
        return None
    shas = sorted(set(other.values()))
    which = ", ".join(sorted(other))
    return (
        f"the FMUs ({which}) were built from parameter file SHA-256 {', '.join(s[:12] + '…' for s in shas)}, the run "
        f"scores against {prov.get('parameter_file')} (SHA-256 {str(mine)[:12]}…): pass that file with --params"
    )
