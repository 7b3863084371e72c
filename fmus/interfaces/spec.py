"""An FMU's interface as data (docs/fmus/README.md §1; docs/interfaces.md §5).

One :class:`Interface` per FMU (``fmus/interfaces/<fmu>.py``) says everything an importer
sees of it, in FMI 2.0 value-reference order: each variable's name, type, causality,
variability, unit, range, start and description, which scalars form an FMI 3.0 array
(:class:`Group`), the capability flags and the default experiment. Generated from it and
never written by hand: the pythonfmu registration (:class:`..adapters.base.AdapterSlave`),
the C variable tables (:mod:`..vartable`), the FMI 2.0 and 3.0 model descriptions
(:mod:`..md_fmi2`, :mod:`..md_fmi3`) and the variable tables in ``docs/fmus/``
(:mod:`..doc_tables`).

A start value may depend on the parameter file the FMU carries: it is then a function of
the :class:`Context` (the parameters and the FMU's resources folder). What a kind fixes at
generation (the native DMPC's horizons) replaces a start and narrows the range to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ...plant_model.conventions import FMU_KINDS, POSE_AXES, POSE_UNITS
from ...plant_model.parameters import StageParameters

__all__ = [
    "FmuInputError",
    "Context",
    "Variable",
    "Group",
    "Interface",
    "FMI_TYPES",
    "UNIT_DEFINITIONS",
    "pose",
    "indexed",
]

FMI_TYPES = ("Real", "Integer", "Boolean", "String")

# FMI 2.0 BaseUnit exponents (kg, m, s, A, K, mol, cd, rad).
UNIT_DEFINITIONS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "rad": {"rad": 1},
    "s": {"s": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "V/(m.s)": {"kg": 1, "m": 1, "s": -4, "A": -1},
    "1": {},
}


class FmuInputError(ValueError):
    """A value set on the FMU is not acceptable (names the variable and the value)."""


# What a refusal of a value pinned at generation (min = max) adds: where to find how to
# generate an FMU with another value (docs/fmus/README.md §2).
PINNED_HINT = " (generated so: the variable's description names the command for another value)"


@dataclass(frozen=True)
class Context:
    """What a start value may depend on: the FMU's parameter file and resources folder."""

    params: StageParameters
    resources: Path
    parameter_file: Path


Start = Any  # a value, or a function of the Context giving it


@dataclass(frozen=True)
class Variable:
    """One FMI 2.0 scalar variable (an FMI 3.0 scalar of the same name unless in an array :class:`Group`)."""

    name: str
    type: str  # FMI 2.0: Real, Integer, Boolean, String
    causality: str  # parameter, input, output
    start: Start
    description: str
    unit: str | None = None
    minimum: float | int | None = None
    maximum: float | int | None = None

    def __post_init__(self) -> None:
        if self.type not in FMI_TYPES:
            raise ValueError(f"variable {self.name}: type {self.type!r} is not one of {', '.join(FMI_TYPES)}")
        if self.causality not in ("parameter", "input", "output"):
            raise ValueError(f"variable {self.name}: causality {self.causality!r} is not parameter, input or output")

    @property
    def variability(self) -> str:
        """Parameters are fixed; Real signals continuous, other signals discrete."""
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"

    @property
    def initial(self) -> str | None:
        """``exact`` for parameters and outputs (inputs carry no initial)."""
        return None if self.causality == "input" else "exact"

    def start_value(self, ctx: Context) -> Any:
        """The start value for this FMU's parameter file, as its type's Python value."""
        value = self.start(ctx) if callable(self.start) else self.start
        return self.check(value, limits=False)

    def check(self, value: Any, limits: bool = True) -> Any:
        """``value`` as this variable's Python type; FmuInputError naming it when not finite or out of range."""
        if self.type == "Real":
            value = float(value)
            if not math.isfinite(value):
                raise FmuInputError(f"{self.name} = {value!r} is not a finite number")
        elif self.type == "Integer":
            value = int(value)
        elif self.type == "Boolean":
            value = bool(value)
        else:
            value = "" if value is None else str(value)
        pinned = self.minimum is not None and self.minimum == self.maximum and not isinstance(value, str)
        if limits and pinned and value != self.minimum:
            raise FmuInputError(f"{self.name} = {value!r} is fixed at {self.minimum!r} in this FMU{PINNED_HINT}")
        if limits and self.minimum is not None and value < self.minimum:
            raise FmuInputError(f"{self.name} = {value!r} is below its minimum {self.minimum!r}")
        if limits and self.maximum is not None and value > self.maximum:
            raise FmuInputError(f"{self.name} = {value!r} is above its maximum {self.maximum!r}")
        return value


@dataclass(frozen=True)
class Group:
    """Consecutive scalars; with ``array`` set, one FMI 3.0 Float64 array of that name and shape (len,)."""

    variables: tuple[Variable, ...]
    array: str | None = None
    what: str = ""  # the array's description (before the list of its FMI 2.0 scalars)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.variables)


@dataclass(frozen=True)
class Interface:
    """One FMU: identifier, description, variables in value-reference order, flags, default experiment.

    ``variable_step``: canHandleVariableCommunicationStepSize in every kind (the FMU takes
    any positive communication step); ``stop_time_s``: the default experiment's stopTime
    (its stepSize is the FMU's ``sample_time`` start, else the parameter file's sample time).
    ``kinds``: the kinds it is built as (:mod:`..kinds`); ``adapter``: the Python adapter's
    (module inside ``fmus.adapters``, class) when it has one; ``model_file``: its C model file.
    """

    name: str
    description: str
    members: tuple[Variable | Group, ...]
    variable_step: bool
    model_file: str
    adapter: tuple[str, str] | None = None
    stop_time_s: float = 1.0
    kinds: tuple[str, ...] = tuple(FMU_KINDS)  # every kind (plant_model.conventions.FMU_KINDS)
    model_dir: Path | None = None  # where model_file is (default: fmus/c/models)
    algorithms: tuple[Path, ...] = ()  # the C sources of its algorithm (plant_model/c, controller/c)
    # "native": the model file is an s6d_native_class over the value table (fmus/c/s6d_native.h);
    # "hooks": it implements the model hooks of fmus/c/s6d_model.h itself
    c_model: str = "native"

    @property
    def variables(self) -> tuple[Variable, ...]:
        """Every scalar, in value-reference order (FMI 2.0)."""
        out: list[Variable] = []
        for m in self.members:
            out += m.variables if isinstance(m, Group) else [m]
        return tuple(out)

    @property
    def arrays(self) -> tuple[Group, ...]:
        return tuple(m for m in self.members if isinstance(m, Group) and m.array)

    def vr(self, name: str) -> int:
        """The FMI 2.0 value reference of ``name``."""
        for vr, v in enumerate(self.variables):
            if v.name == name:
                return vr
        raise KeyError(f"{self.name} has no variable {name!r}")

    def variable(self, name: str) -> Variable:
        return self.variables[self.vr(name)]

    def starts(self, ctx: Context, fixed: dict[str, Any] | None = None) -> list[Any]:
        """Every variable's start value, those in ``fixed`` replaced (checked against the variable's range)."""
        fixed = fixed or {}
        return [v.check(fixed[v.name]) if v.name in fixed else v.start_value(ctx) for v in self.variables]

    def generated(self, fixed: dict[str, Any], maxima: dict[str, Any], note: str) -> Interface:
        """This interface as a generation fixes it: ``fixed`` numbers min = max, ``maxima`` narrowed, ``note`` added."""

        def one(v: Variable) -> Variable:
            if v.name in fixed:
                value = fixed[v.name]
                number = not isinstance(value, str)
                v = replace(
                    v,
                    start=value,
                    minimum=value if number else v.minimum,
                    maximum=value if number else v.maximum,
                    description=f"{v.description}; {note} {v.name}=…",
                )
            if v.name in maxima:
                v = replace(v, maximum=maxima[v.name])
            return v

        members = tuple(
            replace(m, variables=tuple(one(v) for v in m.variables)) if isinstance(m, Group) else one(m)
            for m in self.members
        )
        return replace(self, members=members)

    def step_size(self, ctx: Context, starts: Sequence[Any]) -> float:
        """The default experiment's stepSize: the ``sample_time`` start, else the parameter file's sample time."""
        names = [v.name for v in self.variables]
        if "sample_time" in names:
            return float(starts[names.index("sample_time")])
        from ...controller.defaults import DMPCDefaults

        return float(DMPCDefaults.of(ctx.params).sample_time)


def pose(
    suffix: str, causality: str, description: str, array: str | None = None, what: str = "", start: Start = 0.0
) -> Group:
    """Six Real variables ``x<suffix> … z<suffix>`` in pose order with m/rad units (docs/model.md §0)."""
    scalars = tuple(
        Variable(f"{axis}{suffix}", "Real", causality, start, f"{description} ({axis})", unit=unit)
        for axis, unit in zip(POSE_AXES, POSE_UNITS, strict=True)
    )
    return Group(scalars, array, what)


def indexed(
    names: Iterable[str],
    make: Callable[[int, str], Variable],
    array: str | None = None,
    what: str = "",
) -> Group:
    """A group of variables ``make(i, name)`` for i = 1, 2, … (the legs' voltages, elongations, gains)."""
    return Group(tuple(make(i, n) for i, n in enumerate(names, start=1)), array, what)
