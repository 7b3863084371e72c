"""Benchmark: what recording costs, end to end, beside the same master recording nothing.

Two parts, each interleaved ``repeats`` times in one process (the machine is noisy:
only side-by-side figures are compared):

- ``end_to_end``: 3 s of E5, DMPC with preview 10, through our master — the path of
  ``stage6dof run e5 --controller dmpc --duration 3``: every output recorded (34
  columns, every step) to ``timeseries.csv`` / ``.arrows`` / ``.parquet`` or kept in
  memory, scored from the blocks (BlockScorer) and thinned for the plots, exactly as
  :func:`harness.run.run_scenario` wires it — beside the same master recording
  nothing (``record=[]``). The figure is (loop + closing the recorder + scoring) /
  steps, i.e. the run's wall time without the set-up, which is the same for all; the
  process CPU time per step (writer thread included) beside it. ``overhead_pct`` is
  against the master recording nothing (medians; ``min_overhead_pct`` from each
  variant's least disturbed run); ``us_per_row`` = (variant − nothing) / rows.
  ``csv-reals`` records the Real outputs only (31 columns): recording the DMPC's three
  Integer/Boolean outputs costs two more FMI calls per row (fmi2GetInteger,
  fmi2GetBoolean) into the Python slave, which the other variants pay and the master
  recording nothing does not — the difference is that, not the recorder.
- ``recorder``: the recorder alone on synthetic ctypes buffers of the same shape (three
  sources, 34 columns), ``rows`` captures then close: µs per recorded row for each
  format, with the writer thread and without (``threaded=False``).

``run() -> dict``; ``python -m bench.bench_recorder`` prints it. Never a timed assertion.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

VARIANTS = ("nothing", "memory", "csv", "arrow", "parquet", "csv-reals")
TARGET_OVERHEAD_PCT = 10.0


def _end_to_end_once(variant: str, system: Any, reference: Any, out: Path) -> dict[str, float]:
    from stage6dof.harness.master import Master
    from stage6dof.harness.recorder import KeepRows
    from stage6dof.harness.scoring import BlockScorer, pose_columns
    from stage6dof.harness.timeseries import timeseries_path

    if variant == "nothing":
        master = Master(system, record=[], keep_rows=False)
        scorer = None
    else:
        fmt = variant.split("-")[0]
        path = None if fmt == "memory" else timeseries_path(out, fmt)
        master = Master(system, out_path=path, record_format=None if path is None else fmt, keep_rows=path is None)
        if variant.endswith("-reals"):  # without the DMPC's Integer/Boolean outputs: no extra FMI call per row
            reals = [
                r for r in master.record if master.checked.variables[r.split(".")[0]][r.split(".")[1]].type == "Real"
            ]
            master = Master(system, record=reals, out_path=path, record_format=fmt)
        columns = ["time", *master.record]
        scorer = BlockScorer(reference, columns, None)
        meas, true = pose_columns(columns)
        master.sinks += [scorer, KeepRows([0, *meas, *true], stride=2)]
    t0, c0 = time.perf_counter(), time.process_time()
    result = master.run()
    if scorer is not None:
        scorer.result()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if result.status != "ok":
        raise RuntimeError(f"{variant}: {result.error}")
    n = result.steps
    return {
        "us_per_step": (wall - result.setup_s) / n * 1e6,
        "loop_us_per_step": result.wall_s / n * 1e6,
        "cpu_us_per_step": cpu / n * 1e6,  # set-up included: compare between variants only
        "rows": 0 if variant == "nothing" else result.recorder.rows_recorded,
    }


def end_to_end(duration_s: float = 3.0, repeats: int = 5) -> dict[str, Any]:
    from stage6dof.controller.catalogue import scenario_reference
    from stage6dof.harness.scenarios import RunSpec, build_system
    from stage6dof.plant_model.parameters import load_parameters

    p = load_parameters()
    system = build_system(RunSpec("e5", "dmpc", duration_s=duration_s), p)
    reference = scenario_reference("e5", p)
    runs: dict[str, list[dict[str, float]]] = {v: [] for v in VARIANTS}
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        for _ in range(repeats):
            for v in VARIANTS:
                runs[v].append(_end_to_end_once(v, system, reference, tmp / v))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out: dict[str, Any] = {"duration_s": duration_s, "repeats": repeats, "variants": {}}
    base = statistics.median(r["us_per_step"] for r in runs["nothing"])
    base_cpu = statistics.median(r["cpu_us_per_step"] for r in runs["nothing"])
    for v, rs in runs.items():
        us = statistics.median(r["us_per_step"] for r in rs)
        cpu = statistics.median(r["cpu_us_per_step"] for r in rs)
        rows = rs[0]["rows"]
        steps = int(round(duration_s / system.step_s))
        best = min(r["us_per_step"] for r in rs)
        base_best = min(r["us_per_step"] for r in runs["nothing"])
        out["variants"][v] = {
            "us_per_step": us,
            "min_us_per_step": best,  # the least disturbed run (a loaded machine only adds time)
            "min_overhead_pct": 100.0 * (best - base_best) / base_best,
            "loop_us_per_step": statistics.median(r["loop_us_per_step"] for r in rs),
            "cpu_us_per_step": cpu,
            "runs_us": [r["us_per_step"] for r in rs],
            "rows": rows,
            "overhead_pct": 100.0 * (us - base) / base,
            "us_per_row": (us - base) * steps / rows if rows else None,
            "cpu_us_per_row": (cpu - base_cpu) * steps / rows if rows else None,
        }
    files = ("csv", "arrow", "parquet")
    worst = max(out["variants"][v]["overhead_pct"] for v in files)
    worst_best = max(out["variants"][v]["min_overhead_pct"] for v in files)
    # judged on the least disturbed runs: this VM's two vCPUs differ up to 2x in speed from one run to the next
    out["target"] = {
        "overhead_pct": TARGET_OVERHEAD_PCT,
        "worst_file_overhead_pct": worst,
        "worst_file_min_overhead_pct": worst_best,
        "ok": worst_best <= TARGET_OVERHEAD_PCT,
    }
    return out


def _recorder_once(fmt: str, rows: int, threaded: bool, out: Path) -> float:
    from stage6dof.harness.recorder import Recorder, Source
    from stage6dof.harness.timeseries import timeseries_path

    bufs = [(ctypes.c_double * 9)(), (ctypes.c_double * 18)(), (ctypes.c_double * 6)(), (ctypes.c_int * 3)()]
    sizes = [len(b) for b in bufs]
    col = 1
    sources = []
    for b, n in zip(bufs, sizes, strict=True):
        sources.append(Source(b, [(i, col + i) for i in range(n)]))
        col += n
    names = [f"c{i}" for i in range(col - 1)]
    path = None if fmt == "memory" else timeseries_path(out, fmt)
    kind = None if path is None else fmt
    rec = Recorder(names, path=path, fmt=kind, keep=path is None, sources=sources, threaded=threaded)
    plant, ctrl = bufs[1], bufs[0]
    t0 = time.perf_counter()
    for k in range(rows):
        plant[k % 18] = k * 1.234567e-9  # values change as in a run
        ctrl[k % 9] = 50.0 + k * 1e-7
        rec.capture(k * 1e-4)
    rec.close()
    return (time.perf_counter() - t0) / rows * 1e6


def recorder_alone(rows: int = 60_000, repeats: int = 2) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_alone_"))
    res: dict[str, Any] = {"rows": rows, "columns": 34, "us_per_row": {}}
    try:
        for threaded in (True, False):
            for fmt in ("memory", "csv", "arrow", "parquet"):
                key = f"{fmt}{'' if threaded else ', no writer thread'}"
                res["us_per_row"][key] = statistics.median(
                    _recorder_once(fmt, rows, threaded, tmp / f"{fmt}{threaded}{r}") for r in range(repeats)
                )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return res


def run(duration_s: float = 3.0, repeats: int = 5) -> dict[str, Any]:
    return {"end_to_end": end_to_end(duration_s, repeats), "recorder": recorder_alone(repeats=repeats)}


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
