"""Three trivial pass-through slaves with the variable names of our FMUs (the FMI floor).

``TrivialTrajectory`` (outputs ``x_ref … z_ref``), ``TrivialController`` (inputs
``x_ref …``, ``x_meas …``; outputs ``V_1 … V_6``, ``solver_status``, ``qp_iterations``,
``bound_active``) and ``TrivialPlant`` (inputs ``V_1 … V_6``; outputs ``x_meas …``,
``x …``, ``delta_1 …``). They subclass :class:`fmus.adapters.base.AdapterSlave`, so the
get/set path (value table, NaN check) and the ``model()`` call per step are those of
our FMUs; the "model" does one arithmetic operation per output. Built by
bench/bench_loop.py like our FMUs (pythonfmu, then our binary via fmus.binary).
"""

from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Causality

# staged inside the FMU's package (stage6dof_v…/bench_trivial/), beside fmus/
from ..fmus.adapters.base import AdapterSlave

V_BIAS = 50.0


class _Nothing:
    """The trivial model object (state of nothing)."""

    def snapshot(self) -> tuple:
        return ()

    def restore(self, snap: Any) -> None:
        return None


class TrivialTrajectory(AdapterSlave):
    description = "trivial reference source: x_ref = t·1e-6, the rest 0"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.vr_ref = self.add_pose("_ref", Fmi2Causality.output, "reference")

    def _build(self) -> _Nothing:
        return _Nothing()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.model()
        self._values[self.vr_ref[0]] = (current_time + step_size) * 1e-6
        self._steps += 1
        return True


class TrivialController(AdapterSlave):
    description = "trivial controller: V_i = 50 V + (r_i − y_i)"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        I, O = Fmi2Causality.input, Fmi2Causality.output
        self.vr_ref = self.add_pose("_ref", I, "reference")
        self.vr_meas = self.add_pose("_meas", I, "measured pose")
        self.vr_volts = [self.add("real", f"V_{i}", O, V_BIAS, unit="V") for i in range(1, 7)]
        self.vr_status = self.add("integer", "solver_status", O, 0)
        self.vr_iters = self.add("integer", "qp_iterations", O, 0)
        self.vr_bound = self.add("boolean", "bound_active", O, False)

    def _build(self) -> _Nothing:
        return _Nothing()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.model()
        v = self._values
        ref = [v[i] for i in self.vr_ref]
        meas = [v[i] for i in self.vr_meas]
        for vr, r, y in zip(self.vr_volts, ref, meas, strict=True):
            v[vr] = V_BIAS + (r - y)
        self._steps += 1
        return True


class TrivialPlant(AdapterSlave):
    description = "trivial plant: every pose output and leg = 1e-8 m/V · V_i"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        I, O = Fmi2Causality.input, Fmi2Causality.output
        self.vr_volts = [self.add("real", f"V_{i}", I, V_BIAS, unit="V") for i in range(1, 7)]
        self.vr_meas = self.add_pose("_meas", O, "measured pose")
        self.vr_true = self.add_pose("", O, "true pose")
        self.vr_legs = [self.add("real", f"delta_{i}", O, 0.0, unit="m") for i in range(1, 7)]
        self._groups = (self.vr_meas, self.vr_true, self.vr_legs)

    def _build(self) -> _Nothing:
        return _Nothing()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.model()
        v = self._values
        volts = [v[vr] for vr in self.vr_volts]
        for group in self._groups:
            for vr, x in zip(group, volts, strict=True):
                v[vr] = 1e-8 * x
        self._steps += 1
        return True
