"""System descriptions: FMUs, parameters, connections, step, stop, coupling (issue 4, §1).

A description is built in Python or read from TOML::

    [system]
    step = 1e-4            # communication step, s
    stop = 1.0             # stop time, s
    coupling = "gauss-seidel"          # or "jacobi"
    order = ["controller", "plant", "trajectory"]   # Gauss-Seidel order (INTERFACES.md §1)

    [components.plant]
    fmu = "build/fmus/StagePlant.fmu"
    parameters = { seed = 0 }

    [[connections]]
    from = "plant.x_meas"
    to = "controller.x_meas"

``connect_by_name = true`` in ``[system]`` wires every input to the one output of the
same name on another component (our FMUs' interface is built for that).
:func:`check_system` validates a description against the FMUs' model descriptions and
reports every problem with the item it concerns.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description
from fmpy.model_description import ModelDescription, ScalarVariable

from .errors import SystemError_

__all__ = [
    "Component",
    "Connection",
    "SystemDescription",
    "load_system",
    "check_system",
    "CheckedSystem",
    "COUPLINGS",
]

COUPLINGS = ("gauss-seidel", "jacobi")
_TYPES = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}


@dataclass(frozen=True)
class Component:
    """One FMU instance of the system."""

    name: str
    fmu: Path
    parameters: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """``source`` output → ``target`` input, each ``component.variable``."""

    source: str
    target: str

    def split(self) -> tuple[tuple[str, str], tuple[str, str]]:
        return _split(self.source), _split(self.target)


def _split(ref: str) -> tuple[str, str]:
    comp, sep, var = ref.partition(".")
    if not sep or not comp or not var:
        raise SystemError_(f"connection end {ref!r} must be 'component.variable'")
    return comp, var


@dataclass(frozen=True)
class SystemDescription:
    """What the master runs: components, connections, step, stop time, coupling, order."""

    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    step_s: float = 1e-4
    stop_s: float = 1.0
    coupling: str = "gauss-seidel"
    order: tuple[str, ...] | None = None
    connect_by_name: bool = False

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise SystemError_(f"unknown component {name!r} (components: {', '.join(c.name for c in self.components)})")

    def with_parameters(self, name: str, **values: Any) -> SystemDescription:
        """A copy with parameters of one component added or replaced."""
        comps = tuple(
            Component(c.name, c.fmu, {**c.parameters, **values}) if c.name == name else c for c in self.components
        )
        self.component(name)
        return SystemDescription(
            comps, self.connections, self.step_s, self.stop_s, self.coupling, self.order, self.connect_by_name
        )


def load_system(path: str | Path) -> SystemDescription:
    """Read a system description: TOML (below), or SSP (``.ssp`` archive or ``.ssd``).

    FMU paths are relative to the file.
    """
    file = Path(path)
    if file.suffix.lower() in (".ssp", ".ssd"):
        from .ssp import load_ssp

        return load_ssp(file)
    try:
        doc = tomllib.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SystemError_(f"cannot read system description {str(file)!r}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SystemError_(f"{file}: not valid TOML: {exc}") from exc
    system = doc.get("system", {})
    unknown = set(system) - {"step", "stop", "coupling", "order", "connect_by_name"}
    if unknown:
        raise SystemError_(f"{file}: unknown key(s) in [system]: {', '.join(sorted(unknown))}")
    comps = []
    for name, entry in doc.get("components", {}).items():
        if not isinstance(entry, Mapping) or "fmu" not in entry:
            raise SystemError_(f"{file}: component {name!r} needs an 'fmu' path")
        fmu = Path(entry["fmu"])
        fmu = fmu if fmu.is_absolute() else file.parent / fmu
        comps.append(Component(name, fmu, dict(entry.get("parameters", {}))))
    conns = []
    for i, entry in enumerate(doc.get("connections", []), 1):
        if not isinstance(entry, Mapping) or "from" not in entry or "to" not in entry:
            raise SystemError_(f"{file}: connection {i} needs 'from' and 'to'")
        conns.append(Connection(str(entry["from"]), str(entry["to"])))
    order = system.get("order")
    return SystemDescription(
        tuple(comps),
        tuple(conns),
        step_s=float(system.get("step", 1e-4)),
        stop_s=float(system.get("stop", 1.0)),
        coupling=str(system.get("coupling", "gauss-seidel")),
        order=tuple(order) if order is not None else None,
        connect_by_name=bool(system.get("connect_by_name", False)),
    )


@dataclass
class CheckedSystem:
    """A validated description with the model descriptions and the resolved wiring."""

    description: SystemDescription
    models: dict[str, ModelDescription]
    variables: dict[str, dict[str, ScalarVariable]]
    connections: list[tuple[str, ScalarVariable, str, ScalarVariable]]
    order: list[str]


def _var_type(v: ScalarVariable) -> str:
    return _TYPES.get(v.type, v.type)


def check_system(desc: SystemDescription) -> CheckedSystem:
    """Validate ``desc``; raise :class:`SystemError_` listing every problem found."""
    problems: list[str] = []
    if desc.coupling not in COUPLINGS:
        problems.append(f"coupling {desc.coupling!r} is not one of {', '.join(COUPLINGS)}")
    if not (math.isfinite(desc.step_s) and desc.step_s > 0):
        problems.append(f"communication step {desc.step_s!r} must be a positive number")
    if not (math.isfinite(desc.stop_s) and desc.stop_s > 0):
        problems.append(f"stop time {desc.stop_s!r} must be a positive number")
    if not desc.components:
        problems.append("the system has no components")
    names = [c.name for c in desc.components]
    for n in {n for n in names if names.count(n) > 1}:
        problems.append(f"component name {n!r} is used twice")
    models: dict[str, ModelDescription] = {}
    variables: dict[str, dict[str, ScalarVariable]] = {}
    for c in desc.components:
        if not Path(c.fmu).is_file():
            problems.append(f"component {c.name!r}: FMU file {str(c.fmu)!r} does not exist")
            continue
        try:
            md = read_model_description(str(c.fmu), validate=False)  # our checks name the item
        except Exception as exc:  # fmpy raises plain exceptions for bad files
            problems.append(f"component {c.name!r}: {str(c.fmu)!r} is not a readable FMU ({exc})")
            continue
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            problems.append(f"component {c.name!r}: {c.fmu} is not an FMI 2.0 co-simulation FMU")
            continue
        models[c.name] = md
        variables[c.name] = {v.name: v for v in md.modelVariables}
        for pname, value in c.parameters.items():
            v = variables[c.name].get(pname)
            if v is None:
                problems.append(f"component {c.name!r}: unknown parameter {pname!r}")
            elif v.causality not in ("parameter", "input"):
                problems.append(f"component {c.name!r}: {pname!r} is an {v.causality}, not a parameter")
            elif not _value_fits(v, value):
                problems.append(f"component {c.name!r}: parameter {pname!r} = {value!r} does not fit type {v.type}")

    wiring: list[tuple[str, ScalarVariable, str, ScalarVariable]] = []
    conns = list(desc.connections)
    if desc.connect_by_name:
        conns += _by_name(desc, variables, conns)
    targets: dict[str, str] = {}
    for conn in conns:
        try:
            (sc, sv), (tc, tv) = conn.split()
        except SystemError_ as exc:
            problems.append(str(exc))
            continue
        bad = False
        for comp, var in ((sc, sv), (tc, tv)):
            if comp not in names:
                problems.append(f"connection {conn.source} → {conn.target}: unknown component {comp!r}")
                bad = True
            elif comp in variables and var not in variables[comp]:
                problems.append(f"connection {conn.source} → {conn.target}: {comp!r} has no variable {var!r}")
                bad = True
        if bad or sc not in variables or tc not in variables:
            continue
        s, t = variables[sc][sv], variables[tc][tv]
        if s.causality != "output":
            problems.append(f"connection {conn.source} → {conn.target}: source is an {s.causality}, not an output")
        if t.causality != "input":
            problems.append(f"connection {conn.source} → {conn.target}: target is an {t.causality}, not an input")
        if _var_type(s) != _var_type(t):
            problems.append(f"connection {conn.source} → {conn.target}: type {s.type} does not match {t.type}")
        if conn.target in targets:
            problems.append(f"input {conn.target} is connected twice (from {targets[conn.target]} and {conn.source})")
        targets[conn.target] = conn.source
        wiring.append((sc, s, tc, t))
    for comp, vars_ in variables.items():
        for v in vars_.values():
            ref = f"{comp}.{v.name}"
            unset = v.start is None and v.name not in desc.component(comp).parameters
            if v.causality == "input" and ref not in targets and unset:
                problems.append(f"input {ref} is not connected and has no start value")
    problems += _check_steps(desc, models, variables)
    problems += _check_preview(desc, variables, wiring)
    order: list[str] = []
    if desc.coupling == "gauss-seidel" and not problems:
        order, msg = _order(desc, wiring)
        if msg:
            problems.append(msg)
    if problems:
        raise SystemError_("the system cannot run:\n  - " + "\n  - ".join(problems))
    return CheckedSystem(desc, models, variables, wiring, order or list(names))


def _value_fits(v: ScalarVariable, value: Any) -> bool:
    t = _var_type(v)
    if t == "Real":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if t == "Integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if t == "Boolean":
        return isinstance(value, bool)
    return isinstance(value, str)


def _by_name(
    desc: SystemDescription, variables: dict[str, dict[str, ScalarVariable]], explicit: list[Connection]
) -> list[Connection]:
    taken = {c.target for c in explicit}
    outputs: dict[str, list[str]] = {}
    for comp, vars_ in variables.items():
        for v in vars_.values():
            if v.causality == "output":
                outputs.setdefault(v.name, []).append(comp)
    out = []
    for comp, vars_ in variables.items():
        for v in vars_.values():
            ref = f"{comp}.{v.name}"
            if v.causality != "input" or ref in taken:
                continue
            sources = [s for s in outputs.get(v.name, []) if s != comp]
            if len(sources) > 1:
                raise SystemError_(f"input {ref}: several outputs named {v.name!r} ({', '.join(sources)}); connect it")
            if sources:
                out.append(Connection(f"{sources[0]}.{v.name}", ref))
    return out


def _parameter_value(desc: SystemDescription, variables: dict, comp: str, name: str) -> Any:
    params = desc.component(comp).parameters
    if name in params:
        return params[name]
    v = variables[comp].get(name)
    if v is None or v.start is None:
        return None
    t = _var_type(v)
    return float(v.start) if t == "Real" else int(v.start) if t == "Integer" else v.start


def _check_steps(desc: SystemDescription, models: dict, variables: dict) -> list[str]:
    """An FMU with a ``sample_time`` parameter refuses another step (INTERFACES.md §1)."""
    problems = []
    for comp in variables:
        if "sample_time" in variables[comp] and variables[comp]["sample_time"].causality == "parameter":
            ts = _parameter_value(desc, variables, comp, "sample_time")
            if ts is not None and abs(desc.step_s - ts) > 1e-9 * ts:
                problems.append(
                    f"component {comp!r} is designed for sample_time = {ts!r} s and refuses the step {desc.step_s!r} s"
                )
    return problems


def _check_preview(desc: SystemDescription, variables: dict, wiring: list) -> list[str]:
    """The controller's ``preview_samples`` must equal its reference source's ``lead_samples`` (§2)."""
    problems = []
    for sc, _s, tc, _t in wiring:
        if "lead_samples" in variables[sc] and "preview_samples" in variables[tc]:
            lead = _parameter_value(desc, variables, sc, "lead_samples")
            preview = _parameter_value(desc, variables, tc, "preview_samples")
            if lead != preview:
                problems.append(
                    f"{tc}.preview_samples = {preview} differs from {sc}.lead_samples = {lead} (INTERFACES.md §2)"
                )
                break
    seen = set()
    for sc, _s, tc, _t in wiring:
        if "lead_samples" in variables[sc] and "preview_samples" not in variables[tc] and sc not in seen:
            lead = _parameter_value(desc, variables, sc, "lead_samples")
            if lead:
                problems.append(f"{sc}.lead_samples = {lead} feeds {tc!r}, which takes no preview: use 0")
            seen.add(sc)
    return problems


def _order(desc: SystemDescription, wiring: list) -> tuple[list[str], str | None]:
    names = [c.name for c in desc.components]
    if desc.order is not None:
        order = list(desc.order)
        missing = [n for n in names if n not in order]
        extra = [n for n in order if n not in names]
        dup = {n for n in order if order.count(n) > 1}
        if missing or extra or dup:
            return [], (
                f"order {order} must name every component once"
                + (f"; missing {missing}" if missing else "")
                + (f"; unknown {extra}" if extra else "")
                + (f"; repeated {sorted(dup)}" if dup else "")
            )
        return order, None
    deps = {n: set() for n in names}
    for sc, _s, tc, _t in wiring:
        if sc != tc:
            deps[tc].add(sc)
    order, done = [], set()
    while len(order) < len(names):
        ready = [n for n in names if n not in done and deps[n] <= done]
        if not ready:
            cyc = [n for n in names if n not in done]
            return [], f"the connections form a cycle among {cyc}: name the Gauss-Seidel order in [system] order"
        order += ready
        done |= set(ready)
    return order, None
