"""StagePlant FMU: the 6-DOF stage with actuators and sensors (spec MODEL.md §2-§4).

Inputs ``V_1 … V_6`` (commanded PEA voltages); outputs the measured pose
``x_meas … z_meas``, the true pose ``x … z`` and the leg elongations ``delta_1 …
delta_6``; parameters ``seed``, one switch per realism effect and
``parameter_overrides`` (inline TOML, INTERFACES.md §5). Any positive communication
step (INTERFACES.md §1).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Causality

from ...plant_model.parameters import load_parameters
from ...plant_model.plant import StagePlant as _Plant
from .base import AdapterSlave, FmuInputError

PARAMETER_FILE = "stage6dof.toml"
SWITCHES = ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")


class StagePlant(AdapterSlave):
    """FMI 2.0 co-simulation shell over :class:`plant_model.plant.StagePlant`."""

    description = "6-DOF piezo stage: flexure dynamics, PEA hysteresis/creep, amplifiers, pose sensors"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._file = Path(self.resources or ".") / PARAMETER_FILE
        nominal = load_parameters(self._file)
        P, I, O = Fmi2Causality.parameter, Fmi2Causality.input, Fmi2Causality.output
        self.vr_seed = self.add("integer", "seed", P, 0, minimum=0, description="sensor-noise seed of this run")
        self.vr_switch = [
            self.add("boolean", name, P, bool(getattr(nominal.realism, name)), description=f"realism switch: {name}")
            for name in SWITCHES
        ]
        self.vr_overrides = self.add(
            "string", "parameter_overrides", P, "", description="inline TOML overriding parameter-file entries"
        )
        self.vr_volts = [
            self.add("real", f"V_{i}", I, nominal.actuator.V_bias, unit="V", description=f"commanded voltage, PEA {i}")
            for i in range(1, 7)
        ]
        self._volts = slice(self.vr_volts[0], self.vr_volts[-1] + 1)
        self.vr_meas = self.add_pose("_meas", O, "measured pose")
        self.vr_true = self.add_pose("", O, "true pose")
        self.vr_legs = [
            self.add("real", f"delta_{i}", O, 0.0, unit="m", description=f"elongation of leg {i}") for i in range(1, 7)
        ]
        out_vrs = self.vr_meas + self.vr_true + self.vr_legs
        if out_vrs != list(range(out_vrs[0], out_vrs[0] + 18)):  # registration order keeps them contiguous
            raise AssertionError("StagePlant outputs must have consecutive value references")
        self._outs = slice(out_vrs[0], out_vrs[0] + 18)

    def _overridden(self) -> str:
        text = self._values[self.vr_overrides]
        return f"parameter_overrides {text!r}" if text else "no parameter overridden"

    def _build(self) -> _Plant:
        v = self._values
        params = load_parameters(self._file, v[self.vr_overrides] or None)
        params = params.with_values(**{n: bool(v[vr]) for n, vr in zip(SWITCHES, self.vr_switch, strict=True)})
        try:
            return _Plant(params, seed=int(v[self.vr_seed]))
        except ValueError as exc:
            raise FmuInputError(f"StagePlant: {exc} ({self._overridden()})") from None

    def _publish(self) -> None:
        outs = self._model.outputs()
        total = sum(outs)
        if total - total != 0.0:  # NaN or ±inf among the outputs (one sum on the hot path)
            what = self._model.non_finite() or "an output is not finite"
            raise FmuInputError(f"StagePlant: non-finite {what} at t = {self._model.time!r} s ({self._overridden()})")
        self._values[self._outs] = outs

    def do_step(self, current_time: float, step_size: float) -> bool:
        plant = self.model()
        plant.step(self._values[self._volts], step_size)
        self._publish()
        self._steps += 1
        return True
