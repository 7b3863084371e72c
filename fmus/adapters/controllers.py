"""Controller FMU shells: DMPC and the PID baseline (docs/model.md §5; docs/interfaces.md §1, §2, §5).

Both read the task-space reference ``x_ref … z_ref`` and the measured pose
``x_meas … z_meas`` and write the six voltages ``V_1 … V_6``, so PID is a drop-in for
DMPC. Both are designed for ``sample_time`` and refuse another communication step at
every ``doStep`` (docs/interfaces.md §1).
"""

from __future__ import annotations

from typing import Any

from ...controller.defaults import DMPCDefaults, TrackingDefaults
from ...controller.dmpc import DMPC as _DMPC
from ...controller.pid import PID as _PID
from ...controller.settings import DMPCSettings, PIDSettings
from ...plant_model.conventions import POSE_MEAS, POSE_REF, VOLTAGES
from ...plant_model.parameters import StageParameters, load_parameters
from ..interfaces.dmpc import INTERFACE as DMPC_INTERFACE
from ..interfaces.pid import GAINS
from ..interfaces.pid import INTERFACE as PID_INTERFACE
from .base import AdapterSlave, FmuInputError

STEP_TOLERANCE = 1e-9  # relative, docs/interfaces.md §1
TUNINGS = ("margins", "paper")


class _ControllerSlave(AdapterSlave):
    """Shared inputs/outputs and the step-size check of both controllers."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.defaults = DMPCDefaults.of(self.nominal)
        self.vr_ts, self.vr_delay, self.vr_overrides = self.vrs(
            "sample_time", "loop_delay_samples", "parameter_overrides"
        )
        self.vr_ref = self.vrs(*POSE_REF)
        self.vr_meas = self.vrs(*POSE_MEAS)
        self.vr_volts = self.vrs(*VOLTAGES)
        # the interface keeps each group's value references consecutive: slices
        self._refs = slice(self.vr_ref[0], self.vr_ref[-1] + 1)
        self._meas = slice(self.vr_meas[0], self.vr_meas[-1] + 1)
        self._volts = slice(self.vr_volts[0], self.vr_volts[-1] + 1)

    def _design(self) -> StageParameters:
        """The design model's parameters: the nominal file, with ``parameter_overrides`` if any."""
        text = self._values[self.vr_overrides]
        return load_parameters(self._file, text) if text else self.nominal

    def _check_step(self, step_size: float) -> None:
        ts = self._values[self.vr_ts]
        if abs(step_size - ts) > STEP_TOLERANCE * ts:
            raise FmuInputError(
                f"communication step {step_size!r} s differs from sample_time = {ts!r} s; "
                "set sample_time to the step to run at another rate"
            )

    def _publish(self) -> None:
        self._values[self._volts] = self._model.initial_output.tolist() if self._steps == 0 else self._u

    def do_step(self, current_time: float, step_size: float) -> bool:
        ctrl = self.model()
        self._check_step(step_size)
        v = self._values
        self._u = ctrl.step(v[self._refs], v[self._meas]).tolist()
        self._steps += 1
        self._publish()
        return True

    def reset(self) -> None:
        super().reset()
        self._u = None

    def _after_restore(self) -> None:
        """The last command is what the restored table publishes (before the first step: none)."""
        self._u = list(self._values[self._volts]) if self._steps > 0 else None


class DMPC(_ControllerSlave):
    """FMI 2.0 shell over :class:`controller.dmpc.DMPC` (docs/model.md §5, eqs 15-20)."""

    description = "Discrete-time MPC of the 6-DOF stage (OSQP for constrained steps), Kalman observer"

    interface = DMPC_INTERFACE

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._u = None
        names = ("Np", "Nc", "r_w", "u_min", "u_max", "du_max_in", "du_max_out", "preview_samples")
        self.vr_np, self.vr_nc, self.vr_rw, self.vr_umin, self.vr_umax, self.vr_du_in, self.vr_du_out = self.vrs(
            *names[:-1]
        )
        self.vr_preview = self.vr(names[-1])
        self.vr_status, self.vr_iters, self.vr_bound = self.vrs("solver_status", "qp_iterations", "bound_active")
        self.vr_budget = self.vr("qp_max_iter")
        self.vr_learn_n, self.vr_learn_gain, self.vr_learn_m = self.vrs(
            "learning_period", "learning_gain", "learning_q_halfwidth"
        )

    def _build(self) -> _DMPC:
        v = self._values
        if v[self.vr_umin] >= v[self.vr_umax]:
            raise FmuInputError(f"u_min = {v[self.vr_umin]!r} must be below u_max = {v[self.vr_umax]!r}")
        n_max = TrackingDefaults.of(self.nominal).learning_period_max
        if v[self.vr_learn_n] > n_max:
            raise FmuInputError(
                f"learning_period = {v[self.vr_learn_n]} is above learning_period_max = {n_max} of the parameter file"
            )
        du = (v[self.vr_du_in],) * 3 + (v[self.vr_du_out],) * 3
        design = self._design()
        settings = DMPCSettings.from_parameters(
            design,
            sample_time=v[self.vr_ts],
            Np=v[self.vr_np],
            Nc=v[self.vr_nc],
            r_w=v[self.vr_rw],
            u_min=v[self.vr_umin],
            u_max=v[self.vr_umax],
            du_max=du,
            preview_samples=v[self.vr_preview],
            loop_delay_samples=v[self.vr_delay],
            max_iter=v[self.vr_budget],
            learning_period=v[self.vr_learn_n],
            learning_gain=v[self.vr_learn_gain],
            learning_q_halfwidth=v[self.vr_learn_m],
        )
        return _DMPC(design, settings)

    def _publish(self) -> None:
        super()._publish()
        m, v = self._model, self._values
        v[self.vr_status] = int(m.solver_status)
        v[self.vr_iters] = int(m.qp_iterations)
        v[self.vr_bound] = bool(m.bound_active)


class PID(_ControllerSlave):
    """FMI 2.0 shell over :class:`controller.pid.PID` (docs/model.md §5, PID baseline)."""

    description = "Six leg-space integral loops, margins (default) or paper tuning"

    interface = PID_INTERFACE

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._u = None
        self.vr_tuning = self.vr("tuning")
        self.vr_ki = self.vrs(*GAINS)
        # the tuning rule's gains: the interface's start values (shipped by the build for the nominal loop)
        self._rule_gains = tuple(float(self._starts[vr]) for vr in self.vr_ki)

    def _build(self) -> _PID:
        v = self._values
        tuning = TUNINGS[int(v[self.vr_tuning]) - 1]
        gains = tuple(float(v[vr]) for vr in self.vr_ki)
        explicit = gains != self._rule_gains  # user-set gains win over the tuning rule
        design = self._design()
        nominal_loop = (
            tuning == "margins"
            and v[self.vr_delay] == 0
            and v[self.vr_ts] == self.defaults.sample_time
            and design is self.nominal
        )
        settings = PIDSettings.from_parameters(
            design,
            sample_time=v[self.vr_ts],
            tuning=tuning,
            loop_delay_samples=v[self.vr_delay],
            **({"k_i": gains} if explicit or nominal_loop else {}),
        )
        return _PID(design, settings)
