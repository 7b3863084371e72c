"""Read a system description from a file: TOML (:mod:`.system_file`) or SSP (:mod:`.ssp`)."""

from __future__ import annotations

from pathlib import Path

from .ssp import load_ssp
from .system import SystemDescription
from .system_file import load_system_toml

__all__ = ["load_system"]


def load_system(path: str | Path) -> SystemDescription:
    """Read a system description: TOML, or SSP (``.ssp`` or ``.ssd``).

    FMU paths are relative to the file. Unknown sections and keys, wrong types, an
    unreadable, non-UTF-8 or empty file are refused naming the file and the item.
    """
    file = Path(path)
    if file.suffix.lower() in (".ssp", ".ssd"):
        return load_ssp(file)
    return load_system_toml(file)
