"""The controller side's safe-state limits, from the FMU itself (docs/interfaces.md §7; docs/model.md §5).

The watchdog's ramp (:class:`~harness.hil.watchdog.Ramp`) moves every voltage of the send
list to its bias by at most a per-leg Δu bound per sample. Both come from the FMU that
runs, never from the harness's own copy of the parameter file (which may differ from the
one the FMU was built with):

- **bias** of ``V_i``: the ``start`` value of the output ``V_i`` in the model description
  (the controller FMUs start from the bias, docs/model.md §5);
- **Δu bound** of legs 1-3 / 4-6: the parameters ``du_max_in`` / ``du_max_out`` as the
  instance holds them after initialisation (the model description's start values, or
  what ``--set`` gave); an FMU without them (PID) has no Δu bound of its own, and the
  bound is its *own* parameter file, ``resources/stage6dof.toml`` inside the FMU, with the
  FMU's ``parameter_overrides`` applied.

An FMU that gives neither is refused with one line naming what is missing.
"""

from __future__ import annotations

import math
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...controller.defaults import DMPCDefaults
from ...plant_model.conventions import VOLTAGES
from ...plant_model.parameters import StageParameters, parse_overrides, parse_parameters
from ..errors import HarnessError
from ..fmu_base import InstanceBase
from .watchdog import Ramp

__all__ = ["SafeLimits", "safe_limits", "FMU_PARAMETER_FILE"]

FMU_PARAMETER_FILE = "resources/stage6dof.toml"
DU_PARAMETERS = ("du_max_in", "du_max_out")  # legs 1-3, legs 4-6


@dataclass(frozen=True)
class SafeLimits:
    """Ramp slots (positions in the send list), their bias and Δu bound, and where each came from."""

    slots: tuple[int, ...]
    names: tuple[str, ...]
    bias: tuple[float, ...]
    du: tuple[float, ...]
    bias_source: str
    du_source: str

    def ramp(self) -> Ramp:
        return Ramp(self.slots, self.bias, self.du)

    def as_dict(self) -> dict[str, Any]:
        """For the statistics: ``V_bias`` one number when every voltage shares it, ``du_max_per_sample``
        per ramped voltage (``voltages``, send-list order), and where they came from."""
        uniform = len(set(self.bias)) == 1
        return {
            "voltages": list(self.names),
            "V_bias": self.bias[0] if uniform else list(self.bias),
            "du_max_per_sample": list(self.du),
            "bias_source": self.bias_source,
            "du_source": self.du_source,
        }


def safe_limits(inst: InstanceBase, model: Any, send: tuple[str, ...], fmu: str | Path) -> SafeLimits:
    """The limits above for the voltages in ``send`` (an initialised instance of ``fmu``)."""
    names = {v.name: v for v in model.modelVariables}
    slots = tuple(i for i, n in enumerate(send) if n in VOLTAGES)
    volts = tuple(send[i] for i in slots)
    own: list[StageParameters] = []  # the FMU's own parameter file, read once if needed

    def own_file() -> StageParameters:
        if not own:
            own.append(_own_parameters(inst, names, fmu))
        return own[0]

    bias, bias_source = [], "start values of the voltage outputs (model description)"
    for n in volts:
        start = names[n].start
        if start in (None, ""):
            bias_source = f"V_bias of {fmu}:{FMU_PARAMETER_FILE} (an output without a start value)"
            bias.append(own_file().actuator.V_bias)
        else:
            bias.append(float(start))
    if all(p in names and names[p].causality == "parameter" for p in DU_PARAMETERS):
        du_in, du_out = (float(inst.get_values("Real", [names[p].valueReference])[0]) for p in DU_PARAMETERS)
        du_source = "the FMU's parameters du_max_in, du_max_out"
    else:
        d = DMPCDefaults.of(own_file())
        du_in, du_out = d.du_max_in, d.du_max_out
        du_source = f"du_max_in, du_max_out of {fmu}:{FMU_PARAMETER_FILE} (the FMU has no such parameters)"
    du = tuple(du_in if VOLTAGES.index(n) < 3 else du_out for n in volts)
    _check(fmu, volts, bias, du)
    return SafeLimits(slots, volts, tuple(bias), du, bias_source, du_source)


def _check(fmu: str | Path, volts: tuple[str, ...], bias: list[float], du: tuple[float, ...]) -> None:
    for n, b, d in zip(volts, bias, du, strict=True):
        if not math.isfinite(b):
            raise HarnessError(f"{fmu}: the bias of {n} is {b!r}: the safe state needs a finite voltage")
        if not (math.isfinite(d) and d > 0):
            raise HarnessError(f"{fmu}: the Δu bound of {n} is {d!r} V: the safe-state ramp needs a finite bound > 0")


def _own_parameters(inst: InstanceBase, names: dict[str, Any], fmu: str | Path) -> StageParameters:
    """The parameter file inside the FMU, with the instance's ``parameter_overrides`` (if any)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            text = z.read(FMU_PARAMETER_FILE).decode("utf-8")
    except (OSError, KeyError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise HarnessError(
            f"{fmu}: no Δu bound for the safe-state ramp: no du_max_in/du_max_out parameters and no "
            f"readable {FMU_PARAMETER_FILE} ({exc})"
        ) from exc
    origin = f"{fmu}:{FMU_PARAMETER_FILE}"
    try:
        params = parse_parameters(tomllib.loads(text), origin=origin)
    except tomllib.TOMLDecodeError as exc:
        raise HarnessError(f"{origin}: not valid TOML: {exc}") from exc
    var = names.get("parameter_overrides")
    if var is None or var.causality != "parameter" or var.type != "String":
        return params
    overrides = inst.get_values("String", [var.valueReference])[0]
    if isinstance(overrides, bytes):
        overrides = overrides.decode("utf-8", "replace")
    extra = parse_overrides(overrides) if overrides else {}
    return params.with_values(**extra) if extra else params
