"""A system description's TOML file → :class:`harness.system.SystemDescription`, strictly.

Sections ``[system]``, ``[components.NAME]`` and ``[[connections]]`` only; within them
only the documented keys (README "System descriptions"), each of its type: an unknown
key or section is refused with a "did you mean", a wrong type naming the key and the
value — never a silent default. Values are checked further by
:func:`harness.system.check_system` against the FMUs (docs/interfaces.md §1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..plant_model.conventions import COUPLINGS, GAUSS_SEIDEL
from .errors import SystemDescriptionError
from .limits import DEFAULT_MAX_STEPS, max_steps_value
from .system import Component, Connection, SystemDescription
from .userfiles import check_keys, read_toml

__all__ = ["load_system_toml", "SECTIONS", "SYSTEM_KEYS", "COMPONENT_KEYS", "CONNECTION_KEYS"]

SECTIONS = ("system", "components", "connections")
SYSTEM_KEYS = ("step", "stop", "coupling", "order", "connect_by_name", "max_steps")
COMPONENT_KEYS = ("fmu", "parameters")
CONNECTION_KEYS = ("from", "to")


def _fail(file: Path, msg: str) -> SystemDescriptionError:
    return SystemDescriptionError(f"{file}: {msg}")


def _table(file: Path, where: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _fail(file, f"{where} must be a table, got {value!r}")
    return value


def _seconds(file: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise _fail(file, f"[system] {key} = {value!r} must be a positive number of seconds")
    return float(value)


def _system(file: Path, doc: Mapping[str, Any]) -> dict[str, Any]:
    system = _table(file, "[system]", doc.get("system", {}))
    check_keys(f"{file}: [system]", system, SYSTEM_KEYS, SystemDescriptionError)
    out: dict[str, Any] = {}
    for key, name in (("step", "step_s"), ("stop", "stop_s")):
        if key in system:
            out[name] = _seconds(file, key, system[key])
    coupling = system.get("coupling", GAUSS_SEIDEL)
    if coupling not in COUPLINGS:
        raise _fail(file, f"[system] coupling {coupling!r} is not one of {', '.join(COUPLINGS)}")
    out["coupling"] = coupling
    order = system.get("order")
    if order is not None:
        if not isinstance(order, list) or not all(isinstance(n, str) for n in order):
            raise _fail(file, f"[system] order = {order!r} must be a list of component names")
        out["order"] = tuple(order)
    by_name = system.get("connect_by_name", False)
    if not isinstance(by_name, bool):
        raise _fail(file, f"[system] connect_by_name = {by_name!r} must be true or false")
    out["connect_by_name"] = by_name
    max_steps = system.get("max_steps", DEFAULT_MAX_STEPS)
    if problem := max_steps_value(max_steps):
        raise _fail(file, f"[system] {problem}")
    out["max_steps"] = max_steps
    return out


def _components(file: Path, doc: Mapping[str, Any]) -> tuple[Component, ...]:
    if "components" not in doc:
        raise _fail(file, "no [components.NAME] section: a system needs at least one FMU")
    comps = []
    for name, entry in _table(file, "[components]", doc["components"]).items():
        where = f"[components.{name}]"
        entry = _table(file, where, entry)
        check_keys(f"{file}: {where}", entry, COMPONENT_KEYS, SystemDescriptionError)
        fmu = entry.get("fmu")
        if not isinstance(fmu, str) or not fmu.strip():
            raise _fail(file, f"{where} fmu = {fmu!r} must be the path of an .fmu file")
        path = Path(fmu)
        path = path if path.is_absolute() else file.parent / path
        params = _table(file, f"{where} parameters", entry.get("parameters", {}))
        comps.append(Component(name, path, dict(params)))
    return tuple(comps)


def _connections(file: Path, doc: Mapping[str, Any]) -> tuple[Connection, ...]:
    entries = doc.get("connections", [])
    if not isinstance(entries, list):
        raise _fail(file, f"connections = {entries!r} must be an array of tables ([[connections]])")
    conns = []
    for i, entry in enumerate(entries, 1):
        where = f"[[connections]] #{i}"
        entry = _table(file, where, entry)
        check_keys(f"{file}: {where}", entry, CONNECTION_KEYS, SystemDescriptionError)
        for key in CONNECTION_KEYS:
            if not isinstance(entry.get(key), str):
                raise _fail(file, f"{where} needs {key} = 'component.variable' (got {entry.get(key)!r})")
        conns.append(Connection(entry["from"], entry["to"]))
    return tuple(conns)


def load_system_toml(path: str | Path) -> SystemDescription:
    """Read a TOML system description; FMU paths are relative to the file."""
    file = Path(path)
    doc = read_toml(file, "system description", SystemDescriptionError)
    check_keys(str(file), doc, SECTIONS, SystemDescriptionError)
    settings = _system(file, doc)
    return SystemDescription(_components(file, doc), _connections(file, doc), origin=str(file), **settings)
