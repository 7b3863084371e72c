"""Signal lists of the HIL bridge and which side an FMU is (docs/interfaces.md §7).

A signal list is a TOML file with ``receive = [...]`` and ``send = [...]``: the FMU's
Real inputs set from the peer's values and the FMU's Real outputs sent to the peer, in
datagram order. Defaults: the controller side receives ``x_meas … z_meas`` and sends
``V_1 … V_6``; the plant side the reverse.
"""

from __future__ import annotations

import difflib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from fmpy.model_description import ModelDescription

from ...plant_model.conventions import POSE_MEAS, POSE_REF, VOLTAGES
from ...plant_model.inputfiles import loads_toml, read_regular
from ..errors import HarnessError

__all__ = [
    "CONTROLLER",
    "PLANT",
    "SignalLists",
    "detect_side",
    "default_signals",
    "load_signals",
]

CONTROLLER, PLANT = "controller", "plant"
KEYS = ("receive", "send")  # the keys of a signal-list file
# The most signals a list may name (docs/limits.md §2): a UDP datagram of 8-byte values holds
# fewer than 8192; our FMUs have a few dozen Real variables.
MAX_SIGNALS = 1024


@dataclass(frozen=True)
class SignalLists:
    """What the bridge receives (FMU inputs) and sends (FMU outputs), in datagram order."""

    receive: tuple[str, ...]
    send: tuple[str, ...]


def _io(model: ModelDescription) -> tuple[dict[str, object], dict[str, object]]:
    ins = {v.name: v for v in model.modelVariables if v.causality == "input"}
    outs = {v.name: v for v in model.modelVariables if v.causality == "output"}
    return ins, outs


def detect_side(model: ModelDescription, fmu: str | Path = "<fmu>") -> str:
    """``controller`` (inputs x_ref…, x_meas…; outputs V_1…) or ``plant`` (inputs V_1…; outputs x_meas…)."""
    ins, outs = _io(model)
    if all(n in ins for n in POSE_REF + POSE_MEAS) and all(n in outs for n in VOLTAGES):
        return CONTROLLER
    if all(n in ins for n in VOLTAGES) and all(n in outs for n in POSE_MEAS):
        return PLANT
    raise HarnessError(
        f"cannot tell which side {fmu} is: a controller has inputs {', '.join(POSE_REF + POSE_MEAS)} and outputs "
        f"{', '.join(VOLTAGES)}; a plant has inputs {', '.join(VOLTAGES)} and outputs {', '.join(POSE_MEAS)} "
        f"(this FMU: inputs {sorted(ins)}, outputs {sorted(outs)})"
    )


def default_signals(side: str) -> SignalLists:
    if side == CONTROLLER:
        return SignalLists(POSE_MEAS, VOLTAGES)
    if side == PLANT:
        return SignalLists(VOLTAGES, POSE_MEAS)
    raise HarnessError(f"side {side!r} is not one of {CONTROLLER}, {PLANT}")


def load_signals(path: str | Path | None, side: str, model: ModelDescription, fmu: str | Path = "<fmu>") -> SignalLists:
    """The signal lists of ``path`` (or the side's defaults), checked against the FMU's variables.

    Every ``receive`` name must be a Real input (on the controller side not one of the
    reference inputs, which the bridge sets itself), every ``send`` name a Real output;
    no name twice; no key but ``receive`` and ``send``. Errors are one line naming the
    file, the key or list and the signal (with the closest valid name, if any).
    """
    if path is None:
        lists = default_signals(side)
        origin = "default signal list"
    else:
        file = Path(path)
        origin = str(file)
        try:
            text = read_regular(file, "signal list", "toml", HarnessError).decode("utf-8")
        except OSError as exc:
            raise HarnessError(f"{origin}: cannot read signal list: {exc.strerror or exc}") from exc
        except UnicodeDecodeError as exc:
            raise HarnessError(f"{origin}: not UTF-8 text (byte {exc.start}): not a TOML signal list") from exc
        data = loads_toml(text, origin, HarnessError)
        for key in data:
            if key not in KEYS:
                raise HarnessError(
                    f"{origin}: unknown key {key!r}{_did_you_mean(key, KEYS)}; a signal list has {_keys()}"
                )
        defaults = default_signals(side)
        lists = SignalLists(
            _names(data.get("receive", list(defaults.receive)), origin, "receive"),
            _names(data.get("send", list(defaults.send)), origin, "send"),
        )
    ins, outs = _io(model)
    real_ins = sorted(n for n, v in ins.items() if v.type == "Real" and not (side == CONTROLLER and n in POSE_REF))
    real_outs = sorted(n for n, v in outs.items() if v.type == "Real")
    for name in lists.receive:
        if side == CONTROLLER and name in POSE_REF:
            raise HarnessError(f"{origin}: receive signal {name!r}: the controller side sets the reference itself")
        if name not in real_ins:
            raise HarnessError(
                f"{origin}: receive signal {name!r} is not a Real input of {fmu}{_did_you_mean(name, real_ins)} "
                f"(inputs: {', '.join(real_ins)})"
            )
    for name in lists.send:
        if name not in real_outs:
            raise HarnessError(
                f"{origin}: send signal {name!r} is not a Real output of {fmu}{_did_you_mean(name, real_outs)} "
                f"(outputs: {', '.join(real_outs)})"
            )
    return lists


def _did_you_mean(word: str, choices: object) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _keys() -> str:
    return " and ".join(repr(k) for k in KEYS)


def _short(value: object, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _names(value: object, origin: str, key: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise HarnessError(
            f"{origin}: {key!r} must be a list of signal names, got {type(value).__name__} {_short(value)}"
        )
    for x in value:
        if not isinstance(x, str):
            raise HarnessError(
                f"{origin}: {key!r} must be a list of signal names; item {_short(x)} is {type(x).__name__}"
            )
    if not value:
        raise HarnessError(f"{origin}: {key!r} is empty; a datagram carries at least one value")
    if len(value) > MAX_SIGNALS:
        raise HarnessError(f"{origin}: {key!r} names {len(value)} signals, more than the limit of {MAX_SIGNALS}")
    dup = sorted(name for name, n in Counter(value).items() if n > 1)
    if dup:
        raise HarnessError(f"{origin}: {key!r} names {dup} more than once")
    return tuple(value)
