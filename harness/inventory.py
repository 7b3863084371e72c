"""What is installed and in use: the version, the commit, the FMU folder and its FMUs.

``stage6dof --version`` and ``stage6dof where``. Light on purpose (zip and XML only): the
command line answers these without loading a numerical library.
"""

from __future__ import annotations

import hashlib
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ..plant_model.conventions import FMU_KINDS, FMU_NAMES, VERSION, fmu_dir_origin, project_root

__all__ = ["git_commit", "fmu_inventory", "fmu_parameter_sha256", "version_text", "where_text", "default_fmu_kind"]


def default_fmu_kind(fmu_dir: Path | None = None) -> str:
    """``native`` when every native FMU is built in the FMU folder (default: the one in use), else ``python``.

    The default ``--fmu-kind`` of run, reproduce, export-ssp and sweep (docs/running.md §3).
    """
    folder = (Path(fmu_dir) if fmu_dir is not None else fmu_dir_origin()[0]) / FMU_KINDS["native"]
    return "native" if all((folder / f"{name}.fmu").is_file() for name in FMU_NAMES) else "python"


def git_commit() -> str | None:
    """The checkout's commit (``-dirty`` with local changes); None when installed or without git."""
    root = project_root()
    if root is None or not (root / ".git").exists():
        return None
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("-dirty" if dirty else "")


def _describe(fmu: Path) -> tuple[str, str | None]:
    """(GUID, SHA-256 of the parameter file it carries) of one .fmu; ('unreadable', None) if broken."""
    try:
        with zipfile.ZipFile(fmu) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
            names = set(z.namelist())
            params = z.read("resources/stage6dof.toml") if "resources/stage6dof.toml" in names else None
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return "unreadable", None
    guid = root.get("guid") or root.get("instantiationToken") or "?"
    return guid, hashlib.sha256(params).hexdigest() if params is not None else None


def fmu_parameter_sha256(fmu: Path) -> str | None:
    """SHA-256 of the parameter file an FMU carries (``resources/stage6dof.toml``); None without one."""
    return _describe(Path(fmu))[1]


def fmu_inventory(folder: Path | None = None) -> dict[str, dict[str, tuple[str, str | None]]]:
    """kind → FMU name → (GUID, parameter-file SHA-256), for the FMUs present in the folder."""
    base = folder if folder is not None else fmu_dir_origin()[0]
    out: dict[str, dict[str, tuple[str, str | None]]] = {}
    for kind, sub in FMU_KINDS.items():
        found = {n: _describe(base / sub / f"{n}.fmu") for n in FMU_NAMES if (base / sub / f"{n}.fmu").is_file()}
        if found:
            out[kind] = found
    return out


def where_text() -> str:
    folder, why = fmu_dir_origin()
    kinds = fmu_inventory(folder)
    lines = [f"FMU folder: {folder} ({why})"]
    for kind, sub in FMU_KINDS.items():
        state = f"{len(kinds.get(kind, {}))} of {len(FMU_NAMES)} FMUs" if kind in kinds else "not built"
        lines.append(f"  {kind:7s} {folder / sub if sub else folder}: {state}")
    if not kinds:
        lines.append("  build them with: stage6dof build")
    return "\n".join(lines)


def version_text() -> str:
    folder, why = fmu_dir_origin()
    lines = [
        f"stage6dof {VERSION}",
        f"commit: {git_commit() or 'unknown (not a git checkout)'}",
        f"FMU folder: {folder} ({why})",
    ]
    for kind, fmus in fmu_inventory(folder).items():
        for name, (guid, sha) in fmus.items():
            lines.append(f"  {kind}/{name}: GUID {guid}, parameter file SHA-256 {sha or 'none'}")
    return "\n".join(lines)
