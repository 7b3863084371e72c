"""An FMU state as typed records: data, never code (INTERFACES.md §5).

The C glue (``fmus/c/s6d_state.h``) writes the container — magic, layout version, the
FMU's GUID, its current time and FMI state, the records, a CRC — and checks it when a
state comes back; this module turns an adapter's state (flat mappings of names to
floats, ints, bools, strings and numpy arrays) into records ``(name, type, shape,
bytes)`` and back. Reading back goes by a *template* — the same mapping as the
instance would write it now — so every record must have the name, type and shape the
instance expects, or the state is refused before anything of the instance changes.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["F64", "I64", "U64", "U8", "TEXT", "Record", "StateError", "to_records", "index", "like"]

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
