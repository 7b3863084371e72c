"""StagePlant FMU: the 6-DOF stage with actuators and sensors (docs/model.md §2-§4).

Inputs ``V_1 … V_6`` (commanded PEA voltages); outputs the measured pose
``x_meas … z_meas``, the true pose ``x … z`` and the leg elongations ``delta_1 …
delta_6``; parameters ``seed``, one switch per realism effect and
``parameter_overrides`` (inline TOML, docs/interfaces.md §5). Any positive communication
step (docs/interfaces.md §1).
"""

from __future__ import annotations

from typing import Any

from ...plant_model.conventions import DELTAS, POSE_MEAS, POSE_TRUE, VOLTAGES
from ...plant_model.parameters import load_parameters
from ...plant_model.plant import StagePlant as _Plant
from ..interfaces.stage_plant import INTERFACE, SWITCHES
from .base import AdapterSlave, FmuInputError


class StagePlant(AdapterSlave):
    """FMI 2.0 co-simulation shell over :class:`plant_model.plant.StagePlant`."""

    description = "6-DOF piezo stage: flexure dynamics, PEA hysteresis/creep, amplifiers, pose sensors"

    interface = INTERFACE

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.vr_seed, self.vr_overrides = self.vrs("seed", "parameter_overrides")
        self.vr_switch = self.vrs(*SWITCHES)
        self.vr_volts = self.vrs(*VOLTAGES)
        self._volts = slice(self.vr_volts[0], self.vr_volts[-1] + 1)
        self.vr_meas, self.vr_true, self.vr_legs = self.vrs(*POSE_MEAS), self.vrs(*POSE_TRUE), self.vrs(*DELTAS)
        out_vrs = self.vr_meas + self.vr_true + self.vr_legs
        if out_vrs != list(range(out_vrs[0], out_vrs[0] + 18)):  # the interface keeps them contiguous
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
