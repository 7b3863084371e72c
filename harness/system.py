"""System descriptions: FMUs, parameters, connections, step, stop, coupling (docs/interfaces.md §1).

A description is built in Python or read from TOML::

    [system]
    step = 1e-4            # communication step, s
    stop = 1.0             # stop time, s
    coupling = "gauss-seidel"          # or "jacobi"
    order = ["controller", "plant", "trajectory"]   # Gauss-Seidel order (docs/interfaces.md §1)
    max_steps = 100000000  # stop / step above it is refused (harness.limits)

    [components.plant]
    fmu = "build/fmus/StagePlant.fmu"
    parameters = { seed = 0 }

    [[connections]]
    from = "plant.x_meas"
    to = "controller.x_meas"

``connect_by_name = true`` in ``[system]`` wires every input to the one output of the
same name on another component (our FMUs' interface is built for that). No other
section or key is accepted (:mod:`harness.system_file`). :func:`check_system`
validates a description against the FMUs' model descriptions (and their binaries for
this platform) and reports every problem with the item it concerns, on one line.
"""

from __future__ import annotations

import math
import struct
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from fmpy import read_model_description
from fmpy.model_description import ModelDescription, ScalarVariable

from ..plant_model.conventions import COUPLINGS, FMI_VALUE_TYPES, GAUSS_SEIDEL
from .errors import SystemDescriptionError
from .instances import instance_class
from .limits import DEFAULT_MAX_STEPS, max_steps_value, step_limit_problem
from .userfiles import suggestion

__all__ = [
    "Component",
    "Connection",
    "SystemDescription",
    "check_system",
    "CheckedSystem",
]

_TYPES = FMI_VALUE_TYPES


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
        raise SystemDescriptionError(f"connection end {ref!r} must be 'component.variable'")
    return comp, var


@dataclass(frozen=True)
class SystemDescription:
    """What the master runs: components, connections, step, stop time, coupling, order."""

    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    step_s: float = 1e-4
    stop_s: float = 1.0
    coupling: str = GAUSS_SEIDEL
    order: tuple[str, ...] | None = None
    connect_by_name: bool = False
    max_steps: int = DEFAULT_MAX_STEPS  # stop / step above it is refused (harness.limits)
    origin: str | None = None  # the file it was read from (named in every error)
    start_s: float = 0.0  # t_0, the FMUs' start time: the run is stop / step steps from there

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        names = ", ".join(c.name for c in self.components)
        raise SystemDescriptionError(f"unknown component {name!r} (components: {names})")

    def with_parameters(self, name: str, **values: Any) -> SystemDescription:
        """A copy with parameters of one component added or replaced."""
        comps = tuple(
            Component(c.name, c.fmu, {**c.parameters, **values}) if c.name == name else c for c in self.components
        )
        self.component(name)
        return replace(self, components=comps)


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
    """Validate ``desc``; raise :class:`SystemDescriptionError` listing every problem found, on one line.

    The message starts with the file the description came from (``desc.origin``).
    """
    problems = _check_settings(desc)
    names = [c.name for c in desc.components]
    models, variables = _read_models(desc, problems)
    wiring, targets = _wire(desc, variables, names, problems)
    for comp, vars_ in variables.items():
        for v in vars_.values():
            ref = f"{comp}.{v.name}"
            unset = v.start is None and v.name not in desc.component(comp).parameters
            if v.causality == "input" and ref not in targets and unset:
                problems.append(f"input {ref} is not connected and has no start value")
    problems += _check_steps(desc, models, variables)
    problems += _check_preview(desc, variables, wiring)
    order: list[str] = []
    if desc.coupling == GAUSS_SEIDEL and not problems:
        order, msg = _order(desc, wiring)
        if msg:
            problems.append(msg)
    if problems:
        prefix = f"{desc.origin}: " if desc.origin else ""
        raise SystemDescriptionError(f"{prefix}the system cannot run: " + "; ".join(problems))
    return CheckedSystem(desc, models, variables, wiring, order or list(names))


def _check_settings(desc: SystemDescription) -> list[str]:
    """Coupling, step, stop, the step-count limit (harness.limits), component names."""
    problems: list[str] = []
    if desc.coupling not in COUPLINGS:
        problems.append(f"coupling {desc.coupling!r} is not one of {', '.join(COUPLINGS)}")
    step_ok = _positive(desc.step_s)
    if not step_ok:
        problems.append(f"communication step {desc.step_s!r} must be a positive number")
    if not _positive(desc.stop_s):
        problems.append(f"stop time {desc.stop_s!r} must be a positive number")
    elif step_ok:
        if problem := max_steps_value(desc.max_steps):
            problems.append(problem)
        elif problem := step_limit_problem(desc.stop_s, desc.step_s, desc.max_steps):
            problems.append(problem)
    if not desc.components:
        problems.append("the system has no components")
    names = [c.name for c in desc.components]
    for n in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"component name {n!r} is used twice")
    return problems


def _positive(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def _read_models(
    desc: SystemDescription, problems: list[str]
) -> tuple[dict[str, ModelDescription], dict[str, dict[str, ScalarVariable]]]:
    """Each component's model description, its binary for this platform, its parameters."""
    models: dict[str, ModelDescription] = {}
    variables: dict[str, dict[str, ScalarVariable]] = {}
    for c in desc.components:
        fmu = Path(c.fmu)
        if fmu.is_dir():
            problems.append(f"component {c.name!r}: FMU {str(fmu)!r} is a folder, not an .fmu file")
            continue
        if not fmu.is_file():
            problems.append(f"component {c.name!r}: FMU file {str(fmu)!r} does not exist")
            continue
        try:
            md = read_model_description(str(fmu), validate=False)  # our checks name the item
        except Exception as exc:  # fmpy raises plain exceptions for bad files
            problems.append(f"component {c.name!r}: {str(fmu)!r} is not a readable FMU ({exc})")
            continue
        if md.coSimulation is None or not _supported(md):
            problems.append(f"component {c.name!r}: {fmu} is not an FMI 2.0 or 3.0 co-simulation FMU")
            continue
        if problem := binary_problem(fmu, md.coSimulation.modelIdentifier, instance_class(md).BINARY_FOLDER):
            problems.append(f"component {c.name!r}: {fmu} {problem}")
            continue
        try:
            variables[c.name] = scalar_variables(md)
        except ValueError as exc:
            problems.append(f"component {c.name!r}: {fmu}: {exc}")
            continue
        models[c.name] = md
        problems += _check_parameters(c, variables[c.name])
    return models, variables


def _check_parameters(c: Component, variables: dict[str, ScalarVariable]) -> list[str]:
    problems = []
    settable = [n for n, v in variables.items() if v.causality in ("parameter", "input")]
    for pname, value in c.parameters.items():
        v = variables.get(pname)
        where = f"component {c.name!r}: parameter {pname!r}"
        if v is None:
            problems.append(f"component {c.name!r}: unknown parameter {pname!r}{suggestion(pname, settable)}")
        elif v.causality not in ("parameter", "input"):
            problems.append(f"component {c.name!r}: {pname!r} is an {v.causality}, not a parameter")
        elif not _value_fits(v, value):
            problems.append(f"{where} = {value!r} does not fit type {v.type}")
        elif problem := _out_of_range(v, value):
            problems.append(f"{where} = {value!r} {problem}")
    return problems


def _out_of_range(v: ScalarVariable, value: Any) -> str | None:
    """The model description's min/max (Real, Integer), and the 32-bit range of an FMI Integer."""
    t = _var_type(v)
    if t == "Real" and not math.isfinite(value):
        return "must be a finite number"
    if t == "Integer" and not -(2**31) <= value < 2**31:
        return "does not fit a 32-bit FMI Integer"
    if t not in ("Real", "Integer"):
        return None
    lo = float(v.min) if v.min not in (None, "") else None
    hi = float(v.max) if v.max not in (None, "") else None
    if lo is not None and value < lo:
        return f"is below its minimum {v.min}"
    if hi is not None and value > hi:
        return f"is above its maximum {v.max}"
    return None


def _wire(
    desc: SystemDescription, variables: dict[str, dict[str, ScalarVariable]], names: list[str], problems: list[str]
) -> tuple[list[tuple[str, ScalarVariable, str, ScalarVariable]], dict[str, str]]:
    """The connections (explicit, then by name) resolved to variables; each bad one named."""
    wiring: list[tuple[str, ScalarVariable, str, ScalarVariable]] = []
    conns = list(desc.connections)
    if desc.connect_by_name:
        try:
            conns += _by_name(desc, variables, conns)
        except SystemDescriptionError as exc:
            problems.append(str(exc))
    targets: dict[str, str] = {}
    for conn in conns:
        try:
            (sc, sv), (tc, tv) = conn.split()
        except SystemDescriptionError as exc:
            problems.append(str(exc))
            continue
        here = f"connection {conn.source} → {conn.target}"
        bad = False
        for comp, var in ((sc, sv), (tc, tv)):
            if comp not in names:
                problems.append(f"{here}: unknown component {comp!r}{suggestion(comp, names)}")
                bad = True
            elif comp in variables and var not in variables[comp]:
                problems.append(f"{here}: {comp!r} has no variable {var!r}{suggestion(var, variables[comp])}")
                bad = True
        if bad or sc not in variables or tc not in variables:
            continue
        s, t = variables[sc][sv], variables[tc][tv]
        problems += _connection_problems(here, s, t)
        if conn.target in targets:
            problems.append(f"input {conn.target} is connected twice (from {targets[conn.target]} and {conn.source})")
        targets[conn.target] = conn.source
        wiring.append((sc, s, tc, t))
    return wiring, targets


def _connection_problems(here: str, s: ScalarVariable, t: ScalarVariable) -> list[str]:
    problems = []
    if s.causality != "output":
        problems.append(f"{here}: source is an {s.causality}, not an output")
    if t.causality != "input":
        problems.append(f"{here}: target is an {t.causality}, not an input")
    if _var_type(s) != _var_type(t):
        problems.append(f"{here}: type {s.type} does not match {t.type}")
    return problems


def _value_fits(v: ScalarVariable, value: Any) -> bool:
    t = _var_type(v)
    if t == "Real":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if t == "Integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if t == "Boolean":
        return isinstance(value, bool)
    return isinstance(value, str)


# --- the FMU's binary for this platform ------------------------------------------------
_ELF_MACHINES = {"x86_64": 62, "amd64": 62, "aarch64": 183, "arm64": 183, "i686": 3, "i386": 3}
_MACHO = (b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe", b"\xca\xfe\xba\xbe")


def _supported(md: ModelDescription) -> bool:
    """Whether an instance class of ours opens the model description's FMI version."""
    try:
        instance_class(md)
    except ValueError:
        return False
    return True


def scalar_variables(md: ModelDescription) -> dict[str, ScalarVariable]:
    """The FMU's variables by name as its instance class wires them (:mod:`.fmu_base`: an FMI
    3.0 array's elements as scalars, :mod:`.fmi3_view`)."""
    return instance_class(md).scalars(md)


def binary_problem(fmu: str | Path, model_identifier: str, folder: str | None = None) -> str | None:
    """Why the FMU's binary for this platform cannot load (missing, not a shared library of
    this platform, another machine's), or None. fmpy would fail at instantiation otherwise.
    ``folder``: where its FMI version keeps this platform's binary (the instance class's
    ``BINARY_FOLDER``; default FMI 2.0's).
    """
    from fmpy import platform, sharedLibraryExtension

    folder = folder if folder is not None else platform
    member = f"binaries/{folder}/{model_identifier}{sharedLibraryExtension}"
    try:
        with zipfile.ZipFile(fmu) as z:
            names = z.namelist()
            if member not in names:
                have = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
                return f"has no binary for this platform: no {member} (binaries for: {', '.join(have) or 'none'})"
            with z.open(member) as fh:
                head = fh.read(20)
    except (OSError, zipfile.BadZipFile) as exc:
        return f"cannot be read as an FMU archive ({exc})"
    return _header_problem(member, head, platform)


def _header_problem(member: str, head: bytes, platform: str) -> str | None:
    if platform.startswith("linux"):
        if head[:4] != b"\x7fELF":
            return f"has a {member} that is not an ELF shared library (starts with {head[:4]!r})"
        bits = 64 if head[4:5] == b"\x02" else 32
        if bits != (64 if platform.endswith("64") else 32):
            return f"has a {bits}-bit {member} in the {platform} folder"
        machine = _ELF_MACHINES.get(_machine())
        if machine is not None and len(head) >= 20:
            (found,) = struct.unpack("<H" if head[5:6] == b"\x01" else ">H", head[18:20])
            if found != machine:
                return f"has a {member} built for another processor (ELF machine {found}, this one {machine})"
    elif platform.startswith("darwin") and head[:4] not in _MACHO:
        return f"has a {member} that is not a Mach-O library (starts with {head[:4]!r})"
    elif platform.startswith("win") and head[:2] != b"MZ":
        return f"has a {member} that is not a Windows DLL (starts with {head[:4]!r})"
    return None


def _machine() -> str:
    import platform as host

    return host.machine().lower()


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
                several = ", ".join(sources)
                raise SystemDescriptionError(f"input {ref}: several outputs named {v.name!r} ({several}); connect it")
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
    """An FMU with a ``sample_time`` parameter refuses another step (docs/interfaces.md §1)."""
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
                    f"{tc}.preview_samples = {preview} differs from {sc}.lead_samples = {lead} (docs/interfaces.md §2)"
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
