"""Common base of our pythonfmu slaves (docs/interfaces.md §5; docs/fmus/README.md §1).

What pythonfmu 0.7 leaves out and every FMU of ours needs:

- the variables registered from the FMU's interface (:mod:`..interfaces`): names, types,
  causalities, units, ``min``/``max``, start values for the parameter file carried;
- a value table indexed by value reference, so ``get_real``/``set_real`` are one list
  comprehension (the C layer calls them once per FMI call, not once per variable);
- NaN/inf inputs and out-of-range parameters refused with a message naming the variable;
- an FMU state as typed records (:mod:`.state_records`): the value table, the step count
  and the wrapped library object's complete snapshot — data, never pickled code;
- ``reset()`` (``fmi2Reset``): back to the state after instantiation.

The model description is written from the interface (:mod:`stage6dof.fmus.md_fmi2`), not by pythonfmu.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial
from pythonfmu.variables import Boolean, Integer, Real, String

from ...plant_model.conventions import POSE_AXES, POSE_UNITS, VERSION
from ...plant_model.parameters import load_parameters
from ..interfaces.spec import UNIT_DEFINITIONS, Context, FmuInputError, Interface, Variable
from . import state_records

__all__ = ["AdapterSlave", "FmuInputError", "UNIT_DEFINITIONS", "PARAMETER_FILE"]

PARAMETER_FILE = "stage6dof.toml"
_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output}


@dataclass(frozen=True)
class _VarInfo:
    name: str
    kind: str  # "real" | "integer" | "boolean" | "string"
    causality: Fmi2Causality
    unit: str | None
    minimum: float | None
    maximum: float | None


class AdapterSlave(Fmi2Slave):
    """Base class: the variables of :attr:`interface` registered, the model built lazily.

    Subclasses set ``interface`` (an :class:`~..interfaces.spec.Interface`), implement
    ``_build()`` (construct the library object from the current parameter values) and
    ``do_step``; they read inputs from and write outputs into ``self._values`` by value
    reference (:meth:`vr`, :meth:`vrs`). Without an interface (the benchmarks' trivial
    slaves) variables are declared one by one with :meth:`add`.

    The C layer (``fmus/c/s6d_pymodel.c``, :mod:`.contract`) reads the value table through
    the public :attr:`value_table`, :attr:`value_is_real`, :attr:`value_is_real_input`
    and :attr:`value_kinds`.
    """

    author = "stage6dof"
    license = "MIT"
    version = VERSION
    interface: Interface | None = None

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: list[Any] = []
        self._info: list[_VarInfo] = []
        self._checks: list[Callable[[Any], Any] | None] = []
        self._starts: list[Any] = []
        self._model: Any = None
        self._model_key: tuple[Any, ...] | None = None
        self._param_vrs: list[int] = []
        # per value reference: a Real variable / a Real input (the hot paths of get_real/set_real,
        # and of our C layer, which reads and writes ``_values`` directly for these)
        self._real_vars: list[bool] = []
        self._real_inputs: list[bool] = []
        # per value reference: 2 an Integer, 3 a Boolean (else 0): our C layer reads those from
        # ``_values`` directly too (the recorder reads the DMPC's status outputs every step)
        self._table_kinds: list[int] = []
        self._steps = 0
        self._initialized = False
        self._vr_of: dict[str, int] = {}
        if self.interface is not None:
            self._register(self.interface)

    # --- the C layer's view of the value table (contract.SlaveContract) --------------
    @property
    def value_table(self) -> list[Any]:
        """The value table itself (indexed by value reference): the C layer reads and writes it."""
        return self._values

    @property
    def value_is_real(self) -> list[bool]:
        return self._real_vars

    @property
    def value_is_real_input(self) -> list[bool]:
        return self._real_inputs

    @property
    def value_kinds(self) -> list[int]:
        """Per value reference: 2 an Integer, 3 a Boolean variable, else 0."""
        return self._table_kinds

    # --- registration from the interface ------------------------------------------------
    def _register(self, interface: Interface) -> None:
        self._file = Path(self.resources or ".") / PARAMETER_FILE
        self.nominal = load_parameters(self._file)
        ctx = Context(self.nominal, Path(self.resources or "."), self._file)
        for var, start in zip(interface.variables, interface.starts(ctx), strict=True):
            self._add_variable(var, start)

    def _add_variable(self, var: Variable, start: Any) -> int:
        vr = self.add(
            var.type.lower(),
            var.name,
            _CAUSALITY[var.causality],
            start,
            unit=var.unit,
            description=var.description,
            minimum=var.minimum,
            maximum=var.maximum,
            check=var.check,
        )
        self._vr_of[var.name] = vr
        return vr

    def vr(self, name: str) -> int:
        """The value reference of variable ``name``."""
        return self._vr_of[name]

    def vrs(self, *names: str) -> list[int]:
        return [self._vr_of[n] for n in names]

    # --- declaration ---------------------------------------------------------------
    def add(
        self,
        kind: str,
        name: str,
        causality: Fmi2Causality,
        start: Any,
        *,
        unit: str | None = None,
        description: str | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
        variability: Fmi2Variability | None = None,
        check: Callable[[Any], Any] | None = None,
    ) -> int:
        """Register one scalar variable with its start value; returns its value reference."""
        vr = len(self.vars)
        self._values.append(start)
        self._starts.append(start)
        cls = {"real": Real, "integer": Integer, "boolean": Boolean, "string": String}[kind]
        if variability is None:
            variability = {
                Fmi2Causality.parameter: Fmi2Variability.fixed,
                Fmi2Causality.input: Fmi2Variability.continuous if kind == "real" else Fmi2Variability.discrete,
                Fmi2Causality.output: Fmi2Variability.continuous if kind == "real" else Fmi2Variability.discrete,
            }[causality]
        initial = Fmi2Initial.exact if causality in (Fmi2Causality.output, Fmi2Causality.parameter) else None
        values = self._values

        def getter(vr: int = vr) -> Any:
            return values[vr]

        def setter(value: Any, vr: int = vr) -> None:
            self._store(vr, value)

        var = cls(
            name,
            causality=causality,
            description=description,
            variability=variability,
            initial=initial,
            getter=getter,
            setter=setter,
        )
        self.register_variable(var)
        if causality == Fmi2Causality.parameter:
            self._param_vrs.append(vr)
        self._info.append(_VarInfo(name, kind, causality, unit, minimum, maximum))
        if check is None:
            typed = {"real": "Real", "integer": "Integer", "boolean": "Boolean", "string": "String"}[kind]
            check = Variable(name, typed, causality.name, start, description or "", unit, minimum, maximum).check
        self._checks.append(check)
        self._real_vars.append(kind == "real")
        self._real_inputs.append(kind == "real" and causality == Fmi2Causality.input)
        self._table_kinds.append({"integer": 2, "boolean": 3}.get(kind, 0))
        return vr

    def add_pose(self, suffix: str, causality: Fmi2Causality, description: str) -> list[int]:
        """Six Real variables ``x<suffix> … z<suffix>`` in pose order with m/rad units."""
        return [
            self.add("real", f"{axis}{suffix}", causality, 0.0, unit=unit, description=f"{description} ({axis})")
            for axis, unit in zip(POSE_AXES, POSE_UNITS, strict=True)
        ]

    def _store(self, vr: int, value: Any) -> None:
        info = self._info[vr]
        if info.causality == Fmi2Causality.output:
            raise FmuInputError(f"{info.name} is an output and cannot be set")
        value = self._checks[vr](value)
        if info.causality == Fmi2Causality.parameter:
            if self._initialized:
                raise FmuInputError(f"{info.name} is a fixed parameter: set it before initialisation")
        self._values[vr] = value

    # --- fast value access (one call per FMI call) -----------------------------------
    def get_real(self, vrs: Sequence[int]) -> list[float]:
        v = self._values
        return [v[i] for i in vrs]

    get_integer = get_real
    get_boolean = get_real
    get_string = get_real

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        v, fast = self._values, self._real_inputs
        for vr, x in zip(vrs, values, strict=True):
            if fast[vr]:
                if x - x != 0.0:  # NaN or ±inf, without a function call on the hot path
                    raise FmuInputError(f"input {self._info[vr].name} = {x!r} is not a finite number")
                v[vr] = x
            else:
                self._store(vr, x)

    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        for vr, x in zip(vrs, values, strict=True):
            self._store(vr, x)

    set_boolean = set_integer
    set_string = set_integer

    # --- lifecycle -----------------------------------------------------------------
    def _build(self) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def _publish(self) -> None:
        """Write the model's current outputs into the value table (subclass hook)."""

    def model(self) -> Any:
        """The library object, (re)built when the parameter values differ from its own.

        After initialisation the parameters are fixed, so the model is returned as is.
        """
        if self._initialized and self._model is not None:
            return self._model
        key = tuple(self._values[vr] for vr in self._param_vrs)
        if self._model is None or key != self._model_key:
            self._model = self._build()
            self._model_key = key
            self._publish()
        return self._model

    def exit_initialization_mode(self) -> None:
        self.model()
        self._initialized = True

    def reset(self) -> None:
        """fmi2Reset: every variable back to its start value, the model rebuilt on init."""
        self._values[:] = list(self._starts)
        self._model = None
        self._steps = 0
        self._initialized = False

    # --- FMU state: typed records, never code (docs/interfaces.md §5) ----------------------
    def _snapshot_of(self, model: Any) -> dict[str, Any]:
        """A model's state as a flat mapping of names to numbers, strings and arrays."""
        return model.snapshot()

    def _check_snapshot(self, model: Any, snap: dict[str, Any]) -> None:
        """The model's own check of a state's values (ValueError), before anything changes."""
        if hasattr(model, "check_snapshot"):
            model.check_snapshot(snap)
        state_records.check_model_state(model, snap)  # then the rules every kind shares

    def _restore_into(self, model: Any, snap: dict[str, Any]) -> None:
        model.restore(snap)

    def _values_by_kind(self) -> dict[str, Any]:
        """The value table as one array per variable type (strings one entry each)."""
        v, kinds = self._values, [i.kind for i in self._info]
        out: dict[str, Any] = {
            "real": np.array([v[i] for i, k in enumerate(kinds) if k == "real"], dtype=float),
            "integer": np.array([v[i] for i, k in enumerate(kinds) if k == "integer"], dtype=np.int64),
            "boolean": np.array([v[i] for i, k in enumerate(kinds) if k == "boolean"], dtype=bool),
        }
        out.update({f"string_{i}": v[i] for i, k in enumerate(kinds) if k == "string"})
        return out

    def _fmu_part(self) -> dict[str, Any]:
        return {
            **self._values_by_kind(),
            "steps": self._steps,
            "initialized": self._initialized,
            "has_model": self._model is not None,
        }

    def state_records(self) -> list[state_records.Record]:
        """The FMU state's records: the value table, the step count, the model's state."""
        records = state_records.to_records(self._fmu_part(), "fmu.")
        if self._model is not None:
            records += state_records.to_records(self._snapshot_of(self._model), "model.")
        return records

    def _table_from(self, part: dict[str, Any]) -> list[Any]:
        """A value table from a state's arrays, each value checked like one set by the host."""
        taken = {"real": iter(part["real"]), "integer": iter(part["integer"]), "boolean": iter(part["boolean"])}
        table = []
        for vr, info in enumerate(self._info):
            value = part[f"string_{vr}"] if info.kind == "string" else next(taken[info.kind])
            if info.causality != Fmi2Causality.output:
                value = self._checks[vr](value)
            table.append(value.item() if isinstance(value, np.generic) else value)
        return table

    def load_state_records(self, records: Sequence[Sequence[Any]]) -> None:
        """Restore a state: every record checked against this instance's before anything changes."""
        try:
            found = state_records.index(records)
            part = state_records.like(self._fmu_part(), found, "fmu.")
            table = self._table_from(part)
            model, key = None, None
            if part["has_model"]:
                model, key = self._model_for(table)
                snap = state_records.like(self._snapshot_of(model), found, "model.")
                self._check_snapshot(model, snap)
            elif any(n.startswith("model.") for n in found):
                raise state_records.StateError("a state without a model carries model records")
        except (state_records.StateError, FmuInputError, ValueError) as exc:
            raise FmuInputError(f"FMU state refused, nothing changed: {exc}") from None
        self._values[:] = table
        self._model, self._model_key = model, key
        if model is not None:
            self._restore_into(model, snap)
        self._steps = int(part["steps"])
        self._initialized = bool(part["initialized"])
        self._after_restore()

    def _model_for(self, table: list[Any]) -> tuple[Any, tuple[Any, ...]]:
        """The model for the parameter values of ``table``: this one, or a new one."""
        key = tuple(table[vr] for vr in self._param_vrs)
        if self._model is not None and key == self._model_key:
            return self._model, key
        saved = list(self._values)
        try:
            self._values[:] = table
            return self._build(), key
        finally:
            self._values[:] = saved

    def _after_restore(self) -> None:
        """Subclass hook: derive what the restored value table and model determine."""

    # --- model description ------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's model description with units, ranges, dependencies (slaves without an interface only)."""
        root = super().to_xml(model_options or {})
        used_units = sorted({i.unit for i in self._info if i.unit})
        insert_at = 1  # after CoSimulation: UnitDefinitions, TypeDefinitions, LogCategories, …
        if used_units:
            units = Element("UnitDefinitions")
            for u in used_units:
                unit_el = SubElement(units, "Unit", {"name": u})
                exps = UNIT_DEFINITIONS.get(u, {})
                SubElement(unit_el, "BaseUnit", {k: str(v) for k, v in exps.items()})
            root.insert(insert_at, units)
        variables = root.find("ModelVariables")
        for sv, info in zip(variables, self._info, strict=True):
            child = sv[0]
            if info.unit:
                child.set("unit", info.unit)
            if info.minimum is not None:
                child.set("min", repr(info.minimum) if info.kind == "real" else str(info.minimum))
            if info.maximum is not None:
                child.set("max", repr(info.maximum) if info.kind == "real" else str(info.maximum))
        outputs = root.find("ModelStructure/Outputs")
        if outputs is not None:
            for unknown in outputs:
                unknown.set("dependencies", "")
        return root
