"""Run a whole sweep: resume from ``DIR/runs.csv``, dispatch to an engine, record, report.

:func:`run_sweep` is what ``stage6dof sweep`` calls. Runs already in ``runs.csv`` (by
``run_id``) are skipped, so re-running the same command after Ctrl-C or SIGKILL
finishes the sweep with every run exactly once; ``retry_failed`` runs the failed ones
again. ``runs.parquet`` is rebuilt at the start (so it reflects a killed sweep's rows)
and at the end, also after Ctrl-C.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .engines import make_engine
from .results import ResultStore, columns_for, input_row
from .spec import RunInputs, SweepSpec

__all__ = ["SweepSummary", "run_sweep"]


@dataclass
class SweepSummary:
    """What a call of :func:`run_sweep` did."""

    total: int
    skipped: int
    ran: int
    ok: int
    failed: int
    interrupted: bool
    elapsed_s: float
    workers: int
    engine: str
    out_dir: Path
    csv: Path
    parquet: Path
    report: Path | None

    def line(self) -> str:
        state = "interrupted" if self.interrupted else "done"
        return (
            f"sweep {state}: {self.ran} run(s) in {self.elapsed_s:.1f} s on {self.workers} {self.engine} "
            f"worker(s), {self.skipped} already done, {self.ok} ok / {self.failed} failed of {self.total} "
            f"→ {self.parquet}" + (f", {self.report}" if self.report else "")
        )


def _dispatch(
    spec: SweepSpec,
    pending: list[RunInputs],
    store: ResultStore,
    skipped: int,
    engine_args: tuple[str, int | None, str | None],
    progress: bool,
) -> tuple[int, bool, Any]:
    """Run ``pending`` on the engine, appending each row as it arrives; (runs, interrupted, engine).

    KeyboardInterrupt stops the workers (killed) and returns with ``interrupted``; the
    store is closed either way.
    """
    interrupted = False
    ran = 0
    eng = None
    bar = None
    try:
        if pending:
            eng = make_engine(*engine_args)
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(spec.runs), initial=skipped, unit="run", desc=spec.name, dynamic_ncols=True)
            for run, row in eng.run(pending, spec.fmu_dir):
                if row.get("status") == "interrupted":
                    continue
                store.append({**input_row(run), **row})
                ran += 1
                if bar is not None:
                    bar.update(1)
                    if row.get("status") != "ok":
                        bar.set_postfix_str(f"last failure: {run.controller} run {run.index}")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
        if eng is not None:
            eng.close(kill=interrupted)
        store.close()
    return ran, interrupted, eng


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    report: bool = True,
) -> SweepSummary:
    """Run the runs of ``spec`` not yet in ``out_dir/runs.csv``; returns the summary.

    KeyboardInterrupt (Ctrl-C, or SIGTERM turned into it by the CLI) stops the workers,
    keeps every finished row and returns with ``interrupted = True``.
    """
    out = Path(out_dir)
    store = ResultStore(out, columns_for(spec))
    done = store.open()
    if Path(spec.source).is_file():
        shutil.copyfile(spec.source, out / "sweep.toml")
    skipped_ids = {
        r.run_id for r in spec.runs if r.run_id in done and (not retry_failed or done[r.run_id].get("status") == "ok")
    }
    pending = [r for r in spec.runs if r.run_id not in skipped_ids]
    store.write_parquet(spec.runs)
    t0 = time.perf_counter()
    ran, interrupted, eng = _dispatch(spec, pending, store, len(skipped_ids), (engine, workers, address), progress)
    parquet = store.write_parquet(spec.runs)
    rows = store.table_rows(spec.runs)
    report_path = None
    if report and rows:
        from .report import write_report

        report_path = write_report(out, spec, rows)
    n_ok = sum(r.get("status") == "ok" for r in rows)
    return SweepSummary(
        len(spec.runs),
        len(skipped_ids),
        ran,
        n_ok,
        len(rows) - n_ok,
        interrupted,
        time.perf_counter() - t0,
        getattr(eng, "workers", 0),
        engine,
        out,
        store.csv_path,
        parquet,
        report_path,
    )
