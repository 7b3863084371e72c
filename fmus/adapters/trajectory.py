"""Trajectory FMU: the experiments' references E1-E10 and CSV references (docs/model.md §6).

Outputs ``x_ref … z_ref``. With ``lead_samples`` = L it outputs r(t_k + L·Ts) at step k,
for a previewing controller (docs/interfaces.md §2). ``scenario`` k is experiment Ek, 0 the
CSV file named by ``reference_csv``. ``ramp_in_s`` = S > 0 blends the reference in from
home over its first S seconds (:func:`controller.references.ramp_in`, a quintic
smoothstep), before the lead: the controller previews the blended reference.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...controller.catalogue import scenario_reference
from ...controller.reference_csv import load_reference_csv
from ...controller.references import ramp_in, transformed
from ...plant_model.conventions import POSE_AXES, POSE_REF
from ..interfaces.trajectory import INTERFACE
from .base import AdapterSlave, FmuInputError

GRID_TOLERANCE = 1e-6  # of a step: a communication point this close to t_0 + k·h is on the grid
BLOCK_STEPS = 1000  # reference samples computed per vectorised call


class Trajectory(AdapterSlave):
    """FMI 2.0 shell over :mod:`controller.references`."""

    description = "Reference source for the 6-DOF stage: the paper's experiments or a CSV file"

    interface = INTERFACE

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.vr_scenario, self.vr_csv, self.vr_amp, self.vr_freq = self.vrs(
            "scenario", "reference_csv", "amplitude_scale", "frequency_scale"
        )
        self.vr_centre = self.vrs(*(f"{a}_centre" for a in POSE_AXES))
        self.vr_lead, self.vr_ts, self.vr_ramp = self.vrs("lead_samples", "sample_time", "ramp_in_s")
        self.vr_ref = self.vrs(*POSE_REF)
        self._refs = slice(self.vr_ref[0], self.vr_ref[-1] + 1)
        self._start = 0.0
        self._h: float | None = None
        self._block: list[list[float]] = []
        self._block_k0 = 0

    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        self._start = float(start_time)

    def _build(self) -> Any:
        self._block = []  # samples of the previous reference
        v = self._values
        k = int(v[self.vr_scenario])
        if k == 0:
            if not v[self.vr_csv]:
                raise FmuInputError("scenario = 0 (CSV) needs reference_csv, which is empty")
            base = load_reference_csv(v[self.vr_csv], self.nominal)
        else:
            base = scenario_reference(k, self.nominal)
        shaped = transformed(base, v[self.vr_amp], v[self.vr_freq], tuple(v[vr] for vr in self.vr_centre))
        return ramp_in(shaped, float(v[self.vr_ramp]))

    def _emit(self, t: float) -> None:
        """Outputs for communication point ``t``, led by L samples (docs/interfaces.md §2).

        On the constant-step grid t_k = t_0 + k·h (what our master and most importers
        step) the reference is read at t_0 + (k + L)·h — the direct loop's expression
        (:func:`sample_time_of_step`) — and sampled a block of steps at a time (one
        vectorised call instead of one per step); off the grid (variable steps) at t + L·h.
        """
        lead = int(self._values[self.vr_lead])
        h = self._h or self._values[self.vr_ts]
        k = round((t - self._start) / h)
        if abs(t - (self._start + k * h)) <= GRID_TOLERANCE * h:
            i = k - self._block_k0
            if not 0 <= i < len(self._block):
                steps = np.arange(k, k + BLOCK_STEPS, dtype=np.int64) + lead
                self._block = self._model.sample(self._start + steps * h).tolist()
                self._block_k0, i = k, 0
            r = self._block[i]
        else:
            r = self._model(t + lead * h).tolist()
        self._values[self._refs] = r

    def _publish(self) -> None:
        self._emit(self._start)

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.model()
        ts = self._values[self.vr_ts]
        if self._values[self.vr_lead] > 0 and abs(step_size - ts) > 1e-9 * ts:
            raise FmuInputError(
                f"communication step {step_size!r} s differs from sample_time = {ts!r} s with lead_samples > 0"
            )
        if self._steps == 0:
            self._h = step_size
        self._steps += 1
        self._emit(current_time + step_size)
        return True

    def reset(self) -> None:
        super().reset()
        self._h = None
        self._block = []

    def _snapshot_of(self, model: Any) -> dict[str, Any]:
        """A reference has no state of its own: the grid (start, step) the outputs are read on."""
        return {"start_s": float(self._start), "step_s": float(self._h or 0.0)}

    def _check_snapshot(self, model: Any, snap: dict[str, Any]) -> None:
        start, step = snap["start_s"], snap["step_s"]
        if not (math.isfinite(start) and math.isfinite(step) and step >= 0.0):
            raise ValueError("Trajectory state: start_s must be finite and step_s finite and >= 0")

    def _restore_into(self, model: Any, snap: dict[str, Any]) -> None:
        self._start = snap["start_s"]
        self._h = snap["step_s"] or None
        self._block, self._block_k0 = [], 0
