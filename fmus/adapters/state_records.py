"""An FMU state as typed records: data, never code (docs/interfaces.md §5).

The C glue (``fmus/c/s6d_state.h``) writes the container — magic, layout version, the
FMU's GUID, its current time and FMI state, the records, a CRC — and checks it when a
state comes back; this module turns an adapter's state (flat mappings of names to
floats, ints, bools, strings and numpy arrays) into records ``(name, type, shape,
bytes)`` and back. Reading back goes by a *template* — the same mapping as the
instance would write it now — so every record must have the name, type and shape the
instance expects, or the state is refused before anything of the instance changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "F64",
    "I64",
    "U64",
    "U8",
    "TEXT",
    "Record",
    "StateError",
    "Rule",
    "MODEL_RULES",
    "to_records",
    "index",
    "like",
    "check_model_state",
]

F64, I64, U64, U8, TEXT = 1, 2, 3, 4, 5
TYPE_NAMES = {F64: "f64", I64: "i64", U64: "u64", U8: "u8", TEXT: "text"}
_DTYPES = {F64: np.dtype("<f8"), I64: np.dtype("<i8"), U64: np.dtype("<u8"), U8: np.dtype("u1")}
_KIND_TYPES = {"f": F64, "i": I64, "u": U64, "b": U8}

Record = tuple[str, int, tuple[int, ...], bytes]


class StateError(ValueError):
    """A state's records are not what this instance expects (names the record)."""


def _record(name: str, value: Any) -> Record:
    if isinstance(value, str):
        data = value.encode("utf-8")
        return name, TEXT, (len(data),), data
    if isinstance(value, bool | np.bool_):
        return name, U8, (), bytes([bool(value)])
    if isinstance(value, int | np.integer):
        return name, I64, (), np.asarray(value, dtype=_DTYPES[I64]).tobytes()
    if isinstance(value, float | np.floating):
        return name, F64, (), np.asarray(value, dtype=_DTYPES[F64]).tobytes()
    arr = np.asarray(value)
    rtype = _KIND_TYPES.get(arr.dtype.kind)
    if rtype is None:
        raise StateError(f"state entry {name}: {arr.dtype} values have no record type")
    return name, rtype, tuple(int(d) for d in arr.shape), np.ascontiguousarray(arr, dtype=_DTYPES[rtype]).tobytes()


def to_records(state: Mapping[str, Any], prefix: str = "") -> list[Record]:
    """The records of a flat mapping (names get ``prefix``)."""
    return [_record(prefix + name, value) for name, value in state.items()]


def index(records: Iterable[Sequence[Any]]) -> dict[str, tuple[int, tuple[int, ...], bytes]]:
    """Records by name (as handed over by the C glue); a name given twice is refused."""
    out: dict[str, tuple[int, tuple[int, ...], bytes]] = {}
    for name, rtype, shape, data in records:
        if name in out:
            raise StateError(f"state record {name} appears twice")
        out[name] = (int(rtype), tuple(int(d) for d in shape), bytes(data))
    return out


def _value_like(name: str, template: Any, rtype: int, shape: tuple[int, ...], data: bytes) -> Any:
    _, want_type, want_shape, _ = _record(name, template)
    if rtype != want_type or (want_type != TEXT and shape != want_shape):
        raise StateError(
            f"state record {name}: {TYPE_NAMES.get(rtype, rtype)} of shape {shape}, "
            f"this FMU expects {TYPE_NAMES[want_type]} of shape {want_shape}"
        )
    if rtype == TEXT:
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise StateError(f"state record {name}: not UTF-8 text") from exc
    arr = np.frombuffer(data, dtype=_DTYPES[rtype]).reshape(shape)
    if isinstance(template, bool | np.bool_):
        return bool(arr[()])
    if isinstance(template, int | np.integer):
        return int(arr[()])
    if isinstance(template, float | np.floating):
        return float(arr[()])
    if isinstance(template, list | tuple):
        return type(template)(arr.tolist())
    return arr.astype(np.asarray(template).dtype, copy=True)


def like(
    template: Mapping[str, Any], records: Mapping[str, tuple[int, tuple[int, ...], bytes]], prefix: str = ""
) -> dict[str, Any]:
    """The values of the records named ``prefix + key`` for every key of ``template``.

    Each must exist with the template's type and shape; a record under ``prefix`` that
    the template does not name is refused too.
    """
    out = {}
    for key, tmpl in template.items():
        name = prefix + key
        if name not in records:
            raise StateError(f"state record {name} is missing")
        out[key] = _value_like(name, tmpl, *records[name])
    extra = sorted(n for n in records if n.startswith(prefix) and n[len(prefix) :] not in template)
    if extra:
        raise StateError(f"state record {extra[0]} is not one of this FMU's")
    return out


# --- what a model can continue from (docs/interfaces.md §5, docs/limits.md §6) --------------


@dataclass(frozen=True)
class Rule:
    """A restored record's values: every one finite and inside ``low`` … ``high`` (None: no bound;
    a string: the bound of that name the model has, per leg where it is an array)."""

    record: str
    low: str | float | None = None
    high: str | float | None = None


# Rules per library model (its class name). The C twins apply the same rules with the same
# words: s6d_plant_check_state (plant_model/c/s6d_plant.c), s6d_dmpc_check_state
# (controller/c/s6d_dmpc.c), pidfmu_check_state (fmus/c/models/s6d_pid_fmu.c); the hostile
# state corpus (tests/test_hostile_states.py) holds every kind to them.
MODEL_RULES: Mapping[str, tuple[Rule, ...]] = {
    "StagePlant": (
        Rule("x"),
        Rule("lp", "V_min", "V_max"),
        Rule("v", "V_min", "V_max"),
        Rule("h"),
        Rule("u"),
        Rule("time", 0.0),
        Rule("meas"),
        Rule("noise_block"),
    ),
    "DMPC": (
        Rule("xi"),
        Rule("u_prev", "u_min", "u_max"),
        Rule("preview_window"),
        Rule("du"),
        Rule("y"),
    ),
    "PID": (Rule("u", "u_min", "u_max"), Rule("e")),
}

# The named bounds of each model, read from the instance the state is restored into.
_BOUNDS: Mapping[str, Callable[[Any], dict[str, Any]]] = {
    "StagePlant": lambda m: {"V_min": m.amp.v_min, "V_max": m.amp.v_max},
    "DMPC": lambda m: {"u_min": m._u_min, "u_max": m._u_max},
    "PID": lambda m: {"u_min": m._u_min, "u_max": m._u_max},
}
RANGE_RTOL = 1e-9  # of a range's span: the rounding of a clip's neighbours


def _bound(value: str | float | None, bounds: Mapping[str, Any], n: int) -> np.ndarray | None:
    if value is None:
        return None
    b = bounds[value] if isinstance(value, str) else value
    return np.broadcast_to(np.asarray(b, dtype=float), (n,))


def _check_rule(model: str, rule: Rule, values: Any, bounds: Mapping[str, Any]) -> None:
    flat = np.asarray(values, dtype=float).reshape(-1)
    bad = np.flatnonzero(~np.isfinite(flat))
    if bad.size:
        i = int(bad[0])
        raise StateError(f"{model} state: {rule.record}[{i}] = {float(flat[i])!r} is not finite")
    lo, hi = _bound(rule.low, bounds, flat.size), _bound(rule.high, bounds, flat.size)
    span = (hi - lo) if lo is not None and hi is not None else np.ones(flat.size)
    tol = RANGE_RTOL * np.maximum(np.abs(span), 1.0)
    low_bad = flat < lo - tol if lo is not None else np.zeros(flat.size, bool)
    high_bad = flat > hi + tol if hi is not None else np.zeros(flat.size, bool)
    out = np.flatnonzero(low_bad | high_bad)
    if out.size:
        i = int(out[0])
        lo_text = f"{float(lo[i])!r}" if lo is not None else "-inf"
        hi_text = f"{float(hi[i])!r}" if hi is not None else "inf"
        raise StateError(f"{model} state: {rule.record}[{i}] = {float(flat[i])!r} lies outside {lo_text} … {hi_text}")


def check_model_state(model: Any, snap: Mapping[str, Any]) -> None:
    """Refuse a restored snapshot of ``model`` that breaks one of its :data:`MODEL_RULES` (StateError
    naming the record, the index and the value); a model without rules passes."""
    name = type(model).__name__
    rules = MODEL_RULES.get(name, ())
    bounds = _BOUNDS[name](model) if rules else {}
    for rule in rules:
        if rule.record in snap:
            _check_rule(name, rule, snap[rule.record], bounds)
    for key, value in snap.items():  # any other float record: finite (a rule-less model too)
        if isinstance(value, float) and not math.isfinite(value):
            raise StateError(f"{name} state: {key} = {value!r} is not finite")
