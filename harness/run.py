"""One harness run: build the system, co-simulate through the FMUs, score, write the files.

``DIR/timeseries.csv`` (or ``.arrows`` / ``.parquet`` with ``record_format``, written
block by block by the master's recorder), ``DIR/metrics.json`` (the keys, SI
units and provenance of docs/interfaces.md §6) and the plots. The scores come from the blocks
the recorder hands the scorer during the run (:class:`harness.scoring.BlockScorer`), the
plots from a thinned copy kept beside it: neither reads the file back. A failing run
still writes both files: the rows up to the failure and ``status: "error"`` with the
reason.

A CSV reference whose first pose lies more than 3σ of the sensor noise (docs/model.md §4)
from the stage's initial pose (home) on some axis gets one line on stderr naming the
axes and offsets (unless a window start or a ramp-in was given); ``metrics.json`` holds
the offsets (``reference_start_offset``, ``reference_start_offset_axes``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from ..controller.references import Reference, ReferenceError
from ..plant_model.parameters import DEFAULT_PARAMETER_FILE, ParameterError, StageParameters, load_parameters
from .decimate import EnvelopeRows
from .errors import HarnessError
from .jsonio import write_json
from .master import Master
from .policy import HarnessPolicy, start_offsets
from .provenance import provenance
from .reference_columns import ReferenceColumns, honest_columns
from .scenarios import RunSpec, resolve_run
from .scoring import BlockScorer, pose_columns
from .timeseries import FORMATS, open_writer, timeseries_path

__all__ = ["run_scenario", "start_offset_note"]


def start_offset_note(offsets: dict[str, float], axes: tuple[str, ...]) -> str:
    """The one-line warning for a reference that starts away from the stage."""
    parts = ", ".join(f"{a} by {offsets[a] * 1e6:.3g} {'µm' if a in ('x', 'y', 'z') else 'µrad'}" for a in axes)
    return (
        f"note: the reference starts away from the stage's initial pose (home) on {parts} "
        "(more than 3σ of the sensor noise); the error is scored from t = 0, so this start "
        "transient is in it — use --window-start S to score from S, or --ramp-in S to blend in"
    )


def _error_metrics(spec: RunSpec, exc: Exception, t_start: float) -> dict[str, Any]:
    return {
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


def _offsets(spec: RunSpec, reference: Reference, p: StageParameters) -> dict[str, Any]:
    if spec.scenario != "reference":
        return {}
    offsets, away = start_offsets(reference, p)
    if away and spec.window_start_s is None and not spec.ramp_in_s:
        print(start_offset_note(offsets, away), file=sys.stderr, flush=True)
    return {"reference_start_offset": offsets, "reference_start_offset_axes": list(away)}


def run_scenario(
    spec: RunSpec,
    out_dir: str | Path,
    fmu_dir: Path | None = None,
    params: StageParameters | None = None,
    progress: bool = False,
    plots: bool = True,
    realtime: bool = False,
    record_format: str = "csv",
    parameter_file: Path | None = None,
    loop: str = "auto",
) -> dict[str, Any]:
    """Run one scenario through the FMUs; returns the metrics dict (also on error).

    ``parameter_file``: the file the references, the scoring and the provenance read (default:
    the shipped one; ``params``, if given, must have been loaded from it). ``loop``: the
    master's stepping loop (:data:`harness.master.LOOPS`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    file = Path(parameter_file) if parameter_file is not None else DEFAULT_PARAMETER_FILE
    p = params if params is not None else load_parameters(file)
    t_start = time.perf_counter()
    try:
        if record_format not in FORMATS:
            raise HarnessError(f"--format {record_format!r} is not one of {', '.join(FORMATS)}")
        run = resolve_run(spec, p, fmu_dir)  # worked out once: reference, system, window, inputs
        spec, reference, system, window = run.spec, run.reference, run.system, run.window_start_s
        master = Master(
            system,
            record_every=spec.record_every,
            keep_rows=False,
            progress=progress,
            realtime=realtime,
            inputs=run.inputs,
            loop=loop,
        )
        columns = ["time", *master.record]
        policy = HarnessPolicy.of(p)
        scorer = BlockScorer(reference, columns, window, policy)
        meas, true = pose_columns(columns)
        rows = int(round(system.stop_s / system.step_s)) // spec.record_every + 1
        thin = EnvelopeRows([0, *meas, *true], rows) if plots else None
        master.sinks += [_file_sink(out, record_format, columns, reference), scorer, *([thin] if thin else [])]
        extra = _offsets(spec, reference, p)
    except (HarnessError, ReferenceError, ParameterError) as exc:
        write_json(out / "metrics.json", _error_metrics(spec, exc, t_start))
        raise
    result = master.run()
    scores: dict[str, Any] = {"axes": {}, "window_start_s": window, "reason": None}
    if result.steps > 0 or result.status == "ok":
        scores = scorer.result()
        scores.pop("scenario", None)
    prov = provenance(spec.seed, result.guids, file, {c.name: c.fmu for c in system.components})
    metrics = _metrics(spec, reference, result, scores, record_format, prov)
    metrics["fmu_kind"] = spec.fmu_kind
    metrics.update(extra)
    write_json(out / "metrics.json", metrics)
    if thin is not None and result.steps > 0:
        from .plots import run_plots

        kept = thin.array()
        data = (kept[:, 0], kept[:, 1:7], kept[:, 7:13])
        run_plots(out, reference, spec, data=data, policy=policy, window_s=scores.get("window_start_s"))
    return metrics


def _file_sink(out: Path, record_format: str, columns: list[str], reference: Reference) -> ReferenceColumns:
    """The time-series file's writer, r(t) beside the Trajectory's led output (docs/running.md §2)."""
    names, placed, reference_at = honest_columns(columns[1:])
    writer = open_writer(timeseries_path(out, record_format), ["time", *names], record_format)
    return ReferenceColumns(writer, reference, [0, *(1 + i for i in placed)], [1 + i for i in reference_at])


def _metrics(
    spec: RunSpec, reference: Reference, result: Any, scores: dict, record_format: str, prov: dict[str, Any]
) -> dict[str, Any]:
    return {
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
        "loop": result.loop,
        "setup_s": result.setup_s,
        "real_time_factor": (result.sim_time_s / result.wall_s) if result.wall_s > 0 else None,
        "record_every": spec.record_every,
        "timeseries": FORMATS[record_format],
        "ramp_in_s": spec.ramp_in_s,
        **scores,
        "provenance": prov,
    }
