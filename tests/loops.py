"""Helpers shared by the co-simulation tests: the direct loop and our master on the same run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import LoopResult, simulate
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.pid import PID
from stage6dof.controller.references import Reference
from stage6dof.controller.settings import DMPCSettings, PIDSettings
from stage6dof.harness.master import Master, RunResult
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.parameters import StageParameters, load_parameters
from stage6dof.plant_model.plant import StagePlant

__all__ = ["direct_run", "master_run", "cli_run", "split_rows", "rel_err", "make_controller"]

ROOT = Path(__file__).resolve().parents[1]


def make_controller(p: StageParameters, controller: str, preview: int = 0, tuning: str = "margins"):
    if controller == "dmpc":
        return DMPC(p, DMPCSettings.from_parameters(p, preview_samples=preview))
    return PID(p, PIDSettings.from_parameters(p, tuning=tuning))


def direct_run(
    scenario: str,
    controller: str,
    duration_s: float,
    preview: int = 0,
    tuning: str = "margins",
    coupling: str = "gauss-seidel",
    seed: int = 0,
    reference: Reference | None = None,
) -> LoopResult:
    p = load_parameters()
    ref = reference if reference is not None else scenario_reference(scenario, p)
    return simulate(
        StagePlant(p, seed=seed),
        make_controller(p, controller, preview, tuning),
        ref,
        duration_s,
        p.value("sample_time"),
        coupling=coupling,
        lead_samples=preview,
        seed=seed,
    )


def master_run(
    fmu_dir: Path,
    scenario: str,
    controller: str,
    duration_s: float,
    preview: int = 0,
    tuning: str = "margins",
    coupling: str = "gauss-seidel",
    seed: int = 0,
    csv: Path | None = None,
    **master_kwargs,
) -> RunResult:
    spec = RunSpec(
        scenario,
        controller,
        preview=preview,
        pid_tuning=tuning,
        duration_s=duration_s,
        coupling=coupling,
        seed=seed,
        reference_csv=csv,
    )
    return Master(build_system(spec, load_parameters(), fmu_dir), **master_kwargs).run()


def cli_run(scenario: str, out: Path, fmu_dir: Path, *options: str) -> dict:
    """``stage6dof run SCENARIO --fmu-kind native … --no-plots --quiet --out OUT`` in a fresh process,
    which must succeed; its metrics.json."""
    args = ["run", scenario, "--fmu-kind", "native", "--fmu-dir", str(fmu_dir), *options]
    args += ["--no-plots", "--quiet", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", *args], capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads((Path(out) / "metrics.json").read_text())


def split_rows(result: RunResult) -> dict[str, np.ndarray]:
    """The master's rows by meaning: time, true/measured pose, the controller's V."""
    rows = result.rows()
    cols = result.columns
    idx = {c: i for i, c in enumerate(cols)}
    out = {
        "t": rows[:, 0],
        "pose_true": rows[:, [idx[f"plant.{a}"] for a in POSE_AXES]],
        "pose_measured": rows[:, [idx[f"plant.{a}_meas"] for a in POSE_AXES]],
    }
    if "controller.V_1" in idx:
        out["volts"] = rows[:, [idx[f"controller.V_{i}"] for i in range(1, 7)]]
    return out


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| relative to max |b| (the 1e-12 criterion of docs/interfaces.md §1)."""
    scale = float(np.max(np.abs(b))) or 1.0
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale
