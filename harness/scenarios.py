"""The closed loop of our FMUs as a system description, per experiment and controller.

Trajectory → controller (DMPC or PID) → StagePlant, connected by name, stepped in the
order controller, plant, trajectory (docs/interfaces.md §1). The DMPC's ``preview_samples``
and the Trajectory's ``lead_samples`` are set to the same L (§2). E2 is open loop: the
plant alone, its inputs driven by the stroke voltages of docs/model.md §3.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..controller.catalogue import scenario_number, scenario_reference
from ..controller.defaults import DMPCDefaults
from ..controller.reference_csv import load_reference_csv
from ..controller.references import Reference
from ..plant_model.conventions import FMU_KINDS, GAUSS_SEIDEL
from ..plant_model.conventions import fmu_dir as default_fmu_dir
from ..plant_model.parameters import StageParameters, load_parameters
from .errors import HarnessError
from .limits import DEFAULT_MAX_STEPS, count_problem, step_limit_problem
from .policy import HarnessPolicy
from .ssp import system_to_ssd
from .system import Component, SystemDescription

__all__ = [
    "RunSpec",
    "ResolvedRun",
    "resolve_run",
    "CONTROLLERS",
    "build_system",
    "reference_for",
    "input_functions",
    "score_window",
    "REPORT_CONTROLLERS",
    "export_ssp",
]

CONTROLLERS = ("dmpc", "pid", "none")
TRACKING = (4, 5, 7, 8, 9, 10)  # the experiments scored as tracking (a ramp-in applies to these)
PID_TUNINGS = {"margins": 1, "paper": 2}


@dataclass(frozen=True)
class RunSpec:
    """One run of the harness: what ``stage6dof run`` takes."""

    scenario: str
    controller: str = "dmpc"
    preview: int | None = None  # None: the harness default (parameter file) for the DMPC, 0 for PID
    pid_tuning: str = "margins"
    reference_csv: Path | None = None
    duration_s: float | None = None
    step_s: float | None = None
    coupling: str = GAUSS_SEIDEL
    seed: int = 0
    window_start_s: float | None = None
    record_every: int = 1
    label: str | None = None
    max_steps: int | None = None  # None: harness.limits.DEFAULT_MAX_STEPS
    fmu_kind: str = "python"  # which FMUs: the Python ones or the native (C) ones (conventions.FMU_KINDS)
    ramp_in_s: float = 0.0  # Trajectory's ramp_in_s: blend in from home; scored from then on
    learning_period_s: float | None = None  # DMPC learning across periods (docs/tracking.md §3); None: off
    is_resolved: bool = field(default=False, compare=False, repr=False)  # resolved() made it: a no-op again

    def resolved(self, params: StageParameters) -> RunSpec:
        """Defaults filled in and checked (each error names the option and the value); once."""
        if self.is_resolved:
            return self
        if self.fmu_kind not in FMU_KINDS:
            raise HarnessError(f"--fmu-kind {self.fmu_kind!r} is not one of {', '.join(FMU_KINDS)}")
        if self.controller not in CONTROLLERS:
            raise HarnessError(f"--controller {self.controller!r} is not one of dmpc, pid")
        if self.pid_tuning not in PID_TUNINGS:
            raise HarnessError(f"--pid-tuning {self.pid_tuning!r} is not one of {', '.join(PID_TUNINGS)}")
        if self.scenario == "reference" and self.reference_csv is None:
            raise HarnessError("scenario 'reference' needs --reference FILE.csv")
        number = 0 if self.scenario == "reference" else scenario_number(self.scenario)
        controller = "none" if number == 2 else self.controller  # E2 is open loop (docs/model.md §6)
        preview = self.preview
        if preview is None:
            preview = HarnessPolicy.of(params).harness_preview_samples if controller == "dmpc" else 0
        if preview < 0:
            raise HarnessError(f"--preview {preview} must be >= 0")
        if controller == "pid" and preview:
            raise HarnessError(f"--preview {preview}: only the DMPC takes a preview (PID: 0)")
        if controller == "none":
            preview = 0
        if problem := count_problem("--record-every", self.record_every):  # one rule for both loops
            raise HarnessError(problem)
        if not 0 <= self.seed < 2**31:
            raise HarnessError(f"--seed {self.seed} must lie in 0 … 2**31 - 1 (the plant's Integer seed)")
        if not (math.isfinite(self.ramp_in_s) and self.ramp_in_s >= 0):
            raise HarnessError(f"--ramp-in {self.ramp_in_s} must be a finite number >= 0 s")
        if self.ramp_in_s and (controller == "none" or self.scenario != "reference" and number not in TRACKING):
            raise HarnessError(
                f"--ramp-in {self.ramp_in_s:g}: only for tracking references (a CSV reference, E4, E5, E7 … E10)"
            )
        step = self.step_s if self.step_s is not None else DMPCDefaults.of(params).sample_time
        if not (math.isfinite(step) and step > 0):
            raise HarnessError(f"--step {step} must be a positive number of seconds")
        max_steps = self._max_steps()
        if self.duration_s is not None:
            if not self.duration_s > 0:
                raise HarnessError(f"--duration {self.duration_s} must be > 0")
            if problem := step_limit_problem(self.duration_s, step, max_steps, "--duration"):
                raise HarnessError(problem)
        if self.window_start_s is not None and not (math.isfinite(self.window_start_s) and self.window_start_s >= 0):
            raise HarnessError(f"--window-start {self.window_start_s} must be a number of seconds >= 0")
        learning_period_samples(self.learning_period_s, step, controller)
        return replace(self, preview=preview, controller=controller, step_s=step, max_steps=max_steps, is_resolved=True)

    def _max_steps(self) -> int:
        n = DEFAULT_MAX_STEPS if self.max_steps is None else self.max_steps
        if problem := count_problem("--max-steps", n):
            raise HarnessError(problem)
        return n

    @property
    def name(self) -> str:
        if self.label:
            return self.label
        if self.controller == "dmpc":
            return f"dmpc-preview{self.preview}"
        if self.controller == "pid":
            return f"pid-{self.pid_tuning}"
        return "open-loop"


def learning_period_samples(period_s: float | None, step_s: float, controller: str) -> int:
    """``--period S`` as the DMPC's ``learning_period`` (samples; 0 when not given)."""
    if period_s is None:
        return 0
    if controller != "dmpc":
        raise HarnessError(f"--period {period_s}: only the DMPC learns across periods")
    n = round(period_s / step_s) if math.isfinite(period_s) and period_s > 0 else 0
    if n < 1 or abs(period_s / step_s - n) > 1e-6 * n:
        raise HarnessError(f"--period {period_s} must be a whole number of steps of {step_s:g} s")
    return n


def reference_for(spec: RunSpec, params: StageParameters) -> Reference:
    """The library reference of the run (the metrics compare against it, docs/interfaces.md §6)."""
    if spec.scenario == "reference":
        spec = spec.resolved(params)  # the CSV's last time is bounded by max_steps × step (harness.limits)
        return load_reference_csv(spec.reference_csv, params, max_duration_s=spec.max_steps * spec.step_s)
    return scenario_reference(spec.scenario, params)


def score_window(window_start_s: float | None, reference: Reference, ramp_in_s: float = 0.0) -> float | None:
    """Where the error window starts: ``window_start_s`` (None: the scoring default, the
    first period), and never before the end of a ramp-in (docs/interfaces.md §6)."""
    if not ramp_in_s:
        return window_start_s
    w = window_start_s if window_start_s is not None else float(reference.period_s or 0.0)
    return max(float(w), float(ramp_in_s))


@dataclass(frozen=True)
class ResolvedRun:
    """One run worked out once: the resolved spec, its reference (a CSV parsed once), the
    system, the error window and the input functions (E2's voltages)."""

    spec: RunSpec
    reference: Reference
    system: SystemDescription
    window_start_s: float | None
    inputs: dict[str, Callable[[float], float]]


def resolve_run(spec: RunSpec, params: StageParameters, fmu_dir: Path | None = None) -> ResolvedRun:
    """Everything a run needs before the master starts, each worked out once."""
    spec = spec.resolved(params)
    reference = reference_for(spec, params)
    system = _system_of(spec, reference, params, fmu_dir)
    window = score_window(spec.window_start_s, reference, spec.ramp_in_s)
    return ResolvedRun(spec, reference, system, window, input_functions(spec, params, reference))


def build_system(
    spec: RunSpec, params: StageParameters | None = None, fmu_dir: Path | None = None
) -> SystemDescription:
    """The system description of one run (``spec`` resolved first)."""
    p = params if params is not None else load_parameters()
    spec = spec.resolved(p)
    return _system_of(spec, reference_for(spec, p), p, fmu_dir)


def _system_of(spec: RunSpec, reference: Reference, p: StageParameters, fmu_dir: Path | None) -> SystemDescription:
    """The system of a resolved ``spec`` and its ``reference``."""
    duration = spec.duration_s if spec.duration_s is not None else reference.duration_s
    fmu_dir = (Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()) / FMU_KINDS[spec.fmu_kind]
    plant = Component("plant", fmu_dir / "StagePlant.fmu", {"seed": int(spec.seed)})
    if spec.controller == "none":
        return SystemDescription(
            (plant,), (), spec.step_s, duration, spec.coupling, ("plant",), True, max_steps=spec.max_steps
        )
    scenario = 0 if spec.scenario == "reference" else scenario_number(spec.scenario)
    traj_params: dict = {"scenario": scenario, "lead_samples": int(spec.preview), "sample_time": spec.step_s}
    if scenario == 0:
        traj_params["reference_csv"] = str(Path(spec.reference_csv).resolve())
    if spec.ramp_in_s:
        traj_params["ramp_in_s"] = float(spec.ramp_in_s)
    trajectory = Component("trajectory", fmu_dir / "Trajectory.fmu", traj_params)
    if spec.controller == "dmpc":
        ctrl_params = {"preview_samples": int(spec.preview), "sample_time": spec.step_s}
        if spec.learning_period_s is not None:
            ctrl_params["learning_period"] = learning_period_samples(spec.learning_period_s, spec.step_s, "dmpc")
        ctrl = Component("controller", fmu_dir / "DMPC.fmu", ctrl_params)
    else:
        ctrl = Component(
            "controller", fmu_dir / "PID.fmu", {"tuning": PID_TUNINGS[spec.pid_tuning], "sample_time": spec.step_s}
        )
    return SystemDescription(
        (ctrl, plant, trajectory),
        (),
        spec.step_s,
        duration,
        spec.coupling,
        ("controller", "plant", "trajectory"),
        True,
        max_steps=spec.max_steps,
    )


def input_functions(
    spec: RunSpec, params: StageParameters, reference: Reference | None = None
) -> dict[str, Callable[[float], float]]:
    """E2's open-loop voltages as per-input functions of t_k (empty for closed loops);
    ``reference``: the run's, if loaded already."""
    spec = spec.resolved(params)
    if spec.controller != "none":
        return {}
    ref = reference if reference is not None else reference_for(spec, params)

    def leg(i: int) -> Callable[[float], float]:
        return lambda t: float(ref.sample_volts(np.array([t]))[0, i])

    return {f"plant.V_{i + 1}": leg(i) for i in range(6)}


# The report's four controllers (docs/model.md §6): PID paper, PI margins, DMPC paper form, DMPC with preview.
REPORT_CONTROLLERS: tuple[RunSpec, ...] = (
    RunSpec("e1", "pid", pid_tuning="paper", label="pid-paper"),
    RunSpec("e1", "pid", pid_tuning="margins", label="pi-margins"),
    RunSpec("e1", "dmpc", preview=0, label="dmpc-paper"),
    RunSpec("e1", "dmpc", preview=None, label="dmpc-preview"),
)


def export_ssp(
    out: Path,
    fmu_dir: Path | None = None,
    controller: str = "dmpc",
    scenario: str = "e5",
    preview: int = 0,
    stop_s: float = 1.0,
    seed: int = 0,
    fmu_kind: str = "python",
) -> Path:
    """Write the closed loop Trajectory → controller → StagePlant as an SSP 1.0 archive (FMUs of ``fmu_kind``)."""
    preview = preview if controller == "dmpc" else 0
    spec = RunSpec(scenario, controller, preview=preview, duration_s=stop_s, seed=seed, fmu_kind=fmu_kind)
    desc = build_system(spec, load_parameters(), fmu_dir)
    names = {c.name: Path(c.fmu).name for c in desc.components}
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", system_to_ssd(desc, names))
        for c in desc.components:
            z.write(c.fmu, f"resources/{names[c.name]}")
    return out
