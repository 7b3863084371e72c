"""One harness run: build the system, co-simulate through the FMUs, score, write the files.

``DIR/timeseries.csv`` (streamed by the master), ``DIR/metrics.json`` (issue 4's keys,
SI units, provenance of INTERFACES.md §6) and the plots. A failing run still writes
both files: the rows up to the failure and ``status: "error"`` with the reason.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from ..controller.references import ReferenceError
from ..plant_model.parameters import DEFAULT_PARAMETER_FILE, ParameterError, StageParameters, load_parameters
from .errors import HarnessError
from .jsonio import write_json
from .master import Master
from .provenance import provenance
from .scenarios import RunSpec, build_system, input_functions, reference_for
from .scoring import score_csv

__all__ = ["run_scenario"]


def run_scenario(
    spec: RunSpec,
    out_dir: str | Path,
    fmu_dir: Path | None = None,
    params: StageParameters | None = None,
    progress: bool = False,
    plots: bool = True,
    realtime: bool = False,
    parameter_file: Path | None = None,
) -> dict[str, Any]:
    """Run one scenario through the FMUs; returns the metrics dict (also on error).

    ``parameter_file``: the file the references, the scoring and the provenance read (default:
    the shipped one; ``params``, if given, must have been loaded from it).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    file = Path(parameter_file) if parameter_file is not None else DEFAULT_PARAMETER_FILE
    p = params if params is not None else load_parameters(file)
    t_start = time.perf_counter()
    try:
        spec = spec.resolved(p)
        reference = reference_for(spec, p)
        system = build_system(spec, p, fmu_dir)
        master = Master(
            system,
            record_every=spec.record_every,
            out_csv=out / "timeseries.csv",
            progress=progress,
            realtime=realtime,
            inputs=input_functions(spec, p),
        )
    except (HarnessError, ReferenceError, ParameterError) as exc:
        metrics = {
            "scenario": spec.scenario,
            "controller": spec.name,
            "status": "error",
            "error": str(exc),
            "steps": 0,
            "sim_time_s": 0.0,
            "wall_s": 0.0,
            "setup_s": time.perf_counter() - t_start,
            "axes": {},
        }
        write_json(out / "metrics.json", metrics)
        raise
    result = master.run()
    scores: dict[str, Any] = {"axes": {}, "window_start_s": spec.window_start_s, "reason": None}
    if result.steps > 0 or result.status == "ok":
        scores = score_csv(reference, out / "timeseries.csv", spec.window_start_s)
        scores.pop("scenario", None)
    metrics: dict[str, Any] = {
        "scenario": spec.scenario,
        "reference": reference.name,
        "controller": spec.name,
        "controller_fmu": spec.controller,
        "preview_samples": spec.preview,
        "pid_tuning": spec.pid_tuning if spec.controller == "pid" else None,
        "coupling": spec.coupling,
        "status": result.status,
        "error": result.error,
        "failed_component": result.failed_component,
        "failed_call": result.failed_call,
        "fmu_log": result.log[-20:],
        "steps": result.steps,
        "step_s": spec.step_s,
        "sim_time_s": result.sim_time_s,
        "wall_s": result.wall_s,
        "setup_s": result.setup_s,
        "real_time_factor": (result.sim_time_s / result.wall_s) if result.wall_s > 0 else None,
        "record_every": spec.record_every,
        **scores,
        "provenance": provenance(spec.seed, result.guids, file, {c.name: c.fmu for c in system.components}),
    }
    metrics["status"] = result.status
    write_json(out / "metrics.json", metrics)
    if plots and result.steps > 0:
        from .plots import run_plots

        run_plots(out, reference, spec)
    return metrics
