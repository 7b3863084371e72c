"""Controller FMU shells: DMPC and the PID baseline (spec MODEL.md §5; INTERFACES.md §1, §2, §5).

Both read the task-space reference ``x_ref … z_ref`` and the measured pose
``x_meas … z_meas`` and write the six voltages ``V_1 … V_6``, so PID is a drop-in for
DMPC. Both are designed for ``sample_time`` and refuse another communication step at
every ``doStep`` (INTERFACES.md §1).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Causality

from ...controller.defaults import DMPCDefaults, TrackingDefaults
from ...controller.dmpc import DMPC as _DMPC
from ...controller.learning import LEARN_M_MAX
from ...controller.pid import PID as _PID
from ...controller.settings import DMPCSettings, PIDSettings
from ...plant_model.conventions import PREVIEW_MAX
from ...plant_model.parameters import StageParameters, file_sha256, load_parameters
from .base import AdapterSlave, FmuInputError

PARAMETER_FILE = "stage6dof.toml"
PID_GAINS_FILE = "pid_margins_gains.json"  # written by fmus/build.py
STEP_TOLERANCE = 1e-9  # relative, INTERFACES.md §1
TUNINGS = ("margins", "paper")


def _shipped_gains(resources: Path, parameter_file: Path) -> tuple[float, ...] | None:
    """The margins-rule gains the build computed for the nominal loop, if they fit this parameter file."""
    path = resources / PID_GAINS_FILE
    if not path.is_file():
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("parameter_file_sha256") != file_sha256(parameter_file):
        return None
    return tuple(float(k) for k in data["k_i"])


class _ControllerSlave(AdapterSlave):
    """Shared inputs/outputs and the step-size check of both controllers."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._file = Path(self.resources or ".") / PARAMETER_FILE
        self.nominal = load_parameters(self._file)
        self.defaults = DMPCDefaults.of(self.nominal)
        P = Fmi2Causality.parameter
        self.vr_ts = self.add(
            "real",
            "sample_time",
            P,
            self.defaults.sample_time,
            unit="s",
            minimum=1e-7,
            description="the controller's design sample time; the communication step must equal it",
        )
        self.vr_delay = self.add(
            "integer",
            "loop_delay_samples",
            P,
            0,
            minimum=0,
            maximum=10,
            description="extra loop delay put into the design (0: Gauss-Seidel timing)",
        )
        self.vr_overrides = self.add(
            "string",
            "parameter_overrides",
            P,
            "",
            description="inline TOML overriding parameter-file entries of the design model (default: nominal)",
        )

    def _add_signals(self) -> None:
        I, O = Fmi2Causality.input, Fmi2Causality.output
        self.vr_ref = self.add_pose("_ref", I, "task-space reference")
        self.vr_meas = self.add_pose("_meas", I, "measured pose")
        self.vr_volts = [
            self.add(
                "real", f"V_{i}", O, self.nominal.actuator.V_bias, unit="V", description=f"voltage command, PEA {i}"
            )
            for i in range(1, 7)
        ]
        # registration order keeps each group's value references consecutive: slices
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
    """FMI 2.0 shell over :class:`controller.dmpc.DMPC` (spec §5, eqs 15-20)."""

    description = "Discrete-time MPC of the 6-DOF stage (OSQP for constrained steps), Kalman observer"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._u = None
        p, a, P = self.defaults, self.nominal.actuator, Fmi2Causality.parameter
        self.vr_np = self.add(
            "integer", "Np", P, p.Np, minimum=1, maximum=PREVIEW_MAX, description="prediction horizon"
        )
        self.vr_nc = self.add("integer", "Nc", P, p.Nc, minimum=1, maximum=40, description="control horizon")
        self.vr_rw = self.add("real", "r_w", P, p.r_w, minimum=0.0, description="move weight r_w (µm/V scaling)")
        self.vr_umin = self.add("real", "u_min", P, a.V_min, unit="V", description="lower voltage bound")
        self.vr_umax = self.add("real", "u_max", P, a.V_max, unit="V", description="upper voltage bound")
        self.vr_du_in = self.add(
            "real", "du_max_in", P, p.du_max_in, unit="V", minimum=0.0, description="|Δu| bound per sample, legs 1-3"
        )
        self.vr_du_out = self.add(
            "real", "du_max_out", P, p.du_max_out, unit="V", minimum=0.0, description="|Δu| bound per sample, legs 4-6"
        )
        self.vr_preview = self.add(
            "integer",
            "preview_samples",
            P,
            0,
            minimum=0,
            maximum=PREVIEW_MAX,
            description="reference preview L: the source must run L samples ahead (INTERFACES.md §2)",
        )
        self._add_learning()
        self._add_signals()
        O = Fmi2Causality.output
        self.vr_status = self.add(
            "integer",
            "solver_status",
            O,
            0,
            description="0 fast path, 1 OSQP solved, 2 OSQP inaccurate/max-iter (clipped), 3 failed (u held)",
        )
        self.vr_iters = self.add("integer", "qp_iterations", O, 0, description="OSQP iterations of this step")
        self.vr_bound = self.add("boolean", "bound_active", O, False, description="a bound shaped this step's move")

    def _add_learning(self) -> None:
        """Learning across periods (docs/tracking.md §3): period (0 = off), gain, Q filter."""
        t, P = TrackingDefaults.of(self.nominal), Fmi2Causality.parameter
        self.vr_learn_n = self.add(
            "integer",
            "learning_period",
            P,
            0,
            minimum=0,
            maximum=t.learning_period_max,
            description="learning across periods: the reference's period in samples (0 = off)",
        )
        self.vr_learn_gain = self.add(
            "real",
            "learning_gain",
            P,
            t.learning_gain,
            minimum=0.0,
            maximum=2.0,
            description="learning gain, 0 < γ < 2",
        )
        self.vr_learn_m = self.add(
            "integer",
            "learning_q_halfwidth",
            P,
            t.learning_q_halfwidth,
            minimum=0,
            maximum=LEARN_M_MAX,
            description="half-width of the learning's zero-phase Q filter, samples",
        )

    def _build(self) -> _DMPC:
        v = self._values
        if v[self.vr_umin] >= v[self.vr_umax]:
            raise FmuInputError(f"u_min = {v[self.vr_umin]!r} must be below u_max = {v[self.vr_umax]!r}")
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
    """FMI 2.0 shell over :class:`controller.pid.PID` (spec §5, PID baseline)."""

    description = "Six leg-space integral loops, margins (default) or paper tuning"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._u = None
        P = Fmi2Causality.parameter
        self.vr_tuning = self.add(
            "integer",
            "tuning",
            P,
            1,
            minimum=1,
            maximum=2,
            description="tuning rule: 1 = margins (highest gains with >= 45 deg, >= 6 dB), 2 = paper (25 Hz)",
        )
        # The margins search takes seconds; the build ships its result for the nominal loop.
        self._rule_gains = _shipped_gains(Path(self.resources or "."), self._file)
        if self._rule_gains is None:
            default = _PID(self.nominal, PIDSettings.from_parameters(self.nominal))
            self._rule_gains = tuple(float(k) for k in default.k_i)
        self.vr_ki = [
            self.add(
                "real",
                f"k_i_{i}",
                P,
                self._rule_gains[i - 1],
                unit="V/(m.s)",
                minimum=0.0,
                description=f"integral gain of leg {i}, V per (m s); defaults from the tuning rule",
            )
            for i in range(1, 7)
        ]
        self._add_signals()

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
