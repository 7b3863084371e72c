"""One sweep run in a worker process: a full co-simulation through the FMUs, scored.

:func:`execute` builds the run's system with :func:`harness.scenarios.build_system`,
passes the plant's values as ``parameter_overrides`` (inline TOML; the realism switches
as the plant FMU's Boolean parameters, which the FMU applies after the overrides) and
the controller's FMU parameters, runs it with :class:`harness.master.Master` recording
only the plant's pose columns, scored as the recorder hands over its blocks
(:class:`harness.scoring.BlockScorer`; from the end of a ramp-in on, against the raw
reference). It never raises for a failing run: the row carries
``status = "error"`` and the reason. Worker processes hold one FMU set each (one GIL
per process), of the sweep's ``fmu_kind`` (the Python FMUs or the native ones).
"""

from __future__ import annotations

import math
import os
import re
import signal
import tempfile
import time
from functools import lru_cache
from pathlib import Path
from typing import Any

from ...plant_model.conventions import POSE_AXES
from ...plant_model.parameters import toml_value
from .spec import PLANT_SWITCHES, RunInputs

__all__ = ["execute", "overrides_toml", "worker_init", "METRICS", "RECORD"]

RECORD = [f"plant.{a}_meas" for a in POSE_AXES] + [f"plant.{a}" for a in POSE_AXES]
METRICS = ("max_error_pct", "max_error_true_pct", "max_error", "max_error_true", "rms_error", "rms_error_true")


def overrides_toml(plant: dict[str, Any]) -> str:
    """The plant's ``parameter_overrides`` text (switches excluded: they are FMU parameters)."""
    return "\n".join(f"{k} = {toml_value(v)}" for k, v in plant.items() if k not in PLANT_SWITCHES)


def worker_init() -> None:
    """Worker set-up: one BLAS thread (:mod:`harness.blas`); Ctrl-C is the parent's to handle;
    die with the parent (Linux)."""
    from ..blas import pin

    pin()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


@lru_cache(maxsize=1)
def _nominal() -> Any:
    from ...plant_model.parameters import load_parameters

    return load_parameters()


@lru_cache(maxsize=16)
def _reference(scenario: str, reference_csv: str | None, max_steps: int | None = None) -> Any:
    from ..scenarios import RunSpec, reference_for

    spec = RunSpec(scenario, reference_csv=Path(reference_csv) if reference_csv else None, max_steps=max_steps)
    return reference_for(spec, _nominal())


def _metrics(scores: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for a in POSE_AXES:
        entry = scores.get("axes", {}).get(a, {})
        for m in METRICS:
            v = entry.get(m)
            out[f"{m}_{a}"] = None if v is None or not math.isfinite(v) else float(v)
    settle = scores.get("settling_time_s") or {}
    for a in POSE_AXES:
        if a in settle:
            out[f"settling_time_s_{a}"] = settle[a]
    pcts = [out[f"max_error_pct_{a}"] for a in POSE_AXES if out[f"max_error_pct_{a}"] is not None]
    out["worst_max_error_pct"] = max(pcts) if pcts else None
    return out


_POOL: Any = None


def _pool() -> Any:
    """This worker process's FMU instances, reused from run to run through fmi2Reset."""
    global _POOL
    if _POOL is None:
        from ..master import InstancePool

        _POOL = InstancePool()
    return _POOL


def _system(task: RunInputs, fmu_dir: Path) -> Any:
    """The run's system: the scenario's, the plant's values and the controller's parameters set."""
    from ..scenarios import RunSpec, build_system

    spec = RunSpec(
        task.scenario,
        task.controller_type,
        preview=task.preview,
        pid_tuning=task.tuning or "margins",
        reference_csv=Path(task.reference_csv) if task.reference_csv else None,
        duration_s=task.duration_s,
        coupling=task.coupling,
        seed=task.seed,
        window_start_s=task.window_start_s,
        max_steps=task.max_steps,
        ramp_in_s=task.ramp_in_s,
        fmu_kind=task.fmu_kind,
    )
    plant = dict(task.plant)
    system = build_system(spec, _nominal(), fmu_dir)
    plant_params: dict[str, Any] = {k: bool(v) for k, v in plant.items() if k in PLANT_SWITCHES}
    text = overrides_toml(plant)
    if text:
        plant_params["parameter_overrides"] = text
    if plant_params:
        system = system.with_parameters("plant", **plant_params)
    if task.controller_params:
        system = system.with_parameters("controller", **dict(task.controller_params))
    return system


def execute(task: RunInputs, fmu_dir: str | Path) -> dict[str, Any]:
    """Run one sweep run; returns its row (inputs are added by the caller)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "run_id": task.run_id,
        "status": "error",
        "error": None,
        "note": None,
        "steps": 0,
        "sim_time_s": 0.0,
        "setup_s": None,
        "sim_wall_s": None,
        "worker": f"{os.uname().nodename}:{os.getpid()}",
    }
    try:
        from ..master import Master
        from ..policy import HarnessPolicy
        from ..scenarios import score_window
        from ..scoring import BlockScorer

        system = _system(task, Path(fmu_dir))
        reference = _reference(task.scenario, task.reference_csv, task.max_steps)
        window = score_window(task.window_start_s, reference, task.ramp_in_s)
        scorer = BlockScorer(reference, ["time", *RECORD], window, HarnessPolicy.of(_nominal()))
        result = Master(system, record=RECORD, keep_rows=False, sinks=[scorer], pool=_pool()).run()
        row.update(
            status=result.status,
            error=result.error,
            steps=result.steps,
            sim_time_s=result.sim_time_s,
            setup_s=result.setup_s,
            sim_wall_s=result.wall_s,
        )
        if result.status == "ok":
            scores = scorer.result()
            row.update(_metrics(scores))
            row["note"] = scores.get("reason")
    except Exception as exc:  # one failing run is a row, never the end of the sweep
        row.update(status="error", error=f"{type(exc).__name__}: {exc}")
    row["error"] = _one_line(row["error"])
    row["note"] = _one_line(row["note"])
    row["wall_s"] = time.perf_counter() - t0
    return row


_UNZIP_DIR = re.compile(re.escape(tempfile.gettempdir()) + r"/tmp[A-Za-z0-9_]+/")


def _one_line(text: str | None, limit: int = 600) -> str | None:
    """One line, without the FMUs' random extraction folders (the same run, the same text)."""
    if text is None:
        return None
    flat = _UNZIP_DIR.sub("<fmu>/", " ".join(str(text).split()))
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"
