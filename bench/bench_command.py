"""Benchmark: the user's command as a whole — ``stage6dof run e5 --duration 3`` from start to exit.

``run(repeats) -> dict``; ``python -m bench.bench_command`` prints the table. Never a timed
assertion; every figure below comes from this one run, the variants interleaved
``repeats`` times (the least disturbed run beside the median: the machine is shared).

- ``with_plots``: ``stage6dof run e5 --duration 3 --quiet`` (default FMU kind, CSV and
  the plots), a fresh ``python`` process timed from its start to its exit by the parent;
- ``no_plots``: the same with ``--no-plots``;
- ``loop``: the master's stepping loop of those runs (``wall_s`` of their metrics.json);
- ``c_host``: an fmusim-like start-to-end figure of the same native FMUs — the C host of
  tests/c_host/fmi_host.c as its own process, 3 s of E5 at L = 10, every output of every
  FMU to a file (the FMUs unpacked beforehand, as fmusim unpacks before it starts).

The command runs as a user's shell runs it: with Python's bytecode cache (this workplace
sets ``PYTHONDONTWRITEBYTECODE``, which makes every start compile ~110 modules, ~0.1 s; a
user's shell does not), after one untimed warm-up run that writes the caches.

Targets on this machine (docs/running.md §3): with plots ≤ 1.0 s, ``--no-plots`` ≤ 0.4 s,
judged on the least disturbed run.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TARGETS_S = {"with_plots": 1.0, "no_plots": 0.4}
DURATION_S = 3.0
PREVIEW = 10


def _command(out: Path, plots: bool) -> list[str]:
    cmd = [sys.executable, "-m", "stage6dof.harness", "run", "e5", "--duration", str(DURATION_S), "--quiet"]
    return cmd + ["--out", str(out)] + ([] if plots else ["--no-plots"])


def _timed_command(out: Path, plots: bool) -> tuple[float, float, str]:
    """(start-to-exit s, the master's loop s, the FMU kind) of one ``stage6dof run``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}  # a user's shell
    t0 = time.perf_counter()
    proc = subprocess.run(_command(out, plots), capture_output=True, text=True, check=False, timeout=600, env=env)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"stage6dof run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return elapsed, float(m["wall_s"]), str(m.get("fmu_kind"))


def _host_work(tmp: Path) -> dict[str, Any]:
    from stage6dof.plant_model.conventions import fmu_dir
    from stage6dof.plant_model.parameters import load_parameters
    from tests import native_host as nh

    fmus = nh.unpack_loop(fmu_dir("native"), tmp / "fmus")
    h = load_parameters().value("sample_time")
    n = int(round(DURATION_S / h))
    return {"exe": nh.compile_host(tmp), "plans": nh.write_loop_plans(fmus, tmp, n, h, preview=PREVIEW, seed=0)}


def _timed_host(work: dict[str, Any], record: Path) -> float:
    from tests import native_host as nh

    t0 = time.perf_counter()
    proc = nh.run_host(work["exe"], work["plans"], "-q", record=record)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"the C host failed:\n{proc.stderr[-2000:]}")
    return elapsed


def _figures(runs: list[float]) -> dict[str, Any]:
    return {"runs_s": runs, "median_s": statistics.median(runs), "min_s": min(runs)}


def run(repeats: int = 5) -> dict[str, Any]:
    """The four figures, ``repeats`` interleaved rounds."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_command_"))
    runs: dict[str, list[float]] = {"with_plots": [], "no_plots": [], "loop": [], "c_host": []}
    kinds = set()
    try:
        work = _host_work(tmp)
        _timed_command(tmp / "warm-up", True)  # writes the bytecode and FMU caches, untimed
        for r in range(repeats):
            for key, plots in (("with_plots", True), ("no_plots", False)):
                elapsed, loop_s, kind = _timed_command(tmp / f"{key}{r}", plots)
                runs[key].append(elapsed)
                runs["loop"].append(loop_s)
                kinds.add(kind)
            runs["c_host"].append(_timed_host(work, tmp / "record.f64"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out: dict[str, Any] = {k: _figures(v) for k, v in runs.items()}
    out["fmu_kind"] = ", ".join(sorted(kinds))
    out["repeats"] = repeats
    out["targets_s"] = TARGETS_S
    out["targets"] = {k: out[k]["min_s"] <= t for k, t in TARGETS_S.items()}
    return out


LABELS = {
    "with_plots": "stage6dof run e5 --duration 3 (CSV + plots), start to exit",
    "no_plots": "  … --no-plots, start to exit",
    "loop": "  the master's stepping loop of those runs",
    "c_host": "native FMUs in the C host (fmusim-like), start to exit",
}


def rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The section's rows (seconds, not µs: a command's whole run)."""
    return [
        {
            "what": label,
            "median_s": res[key]["median_s"],
            "min_s": res[key]["min_s"],
            "note": "runs " + ", ".join(f"{x:.3f}" for x in res[key]["runs_s"]) + " s",
        }
        for key, label in LABELS.items()
    ]


def summary_lines(res: dict[str, Any]) -> list[str]:
    def met(ok: bool) -> str:
        return "MET" if ok else "NOT MET"

    lines = [f"the user's command ({res['fmu_kind']} FMUs, {res['repeats']} interleaved rounds, seconds):"]
    for r in rows(res):
        lines.append(f"  {r['what']:<62} median {r['median_s']:.3f}  least disturbed {r['min_s']:.3f}")
    for key, t in res["targets_s"].items():
        lines.append(
            f"target: {LABELS[key].strip(' .…')} ≤ {t:.1f} s: {res[key]['min_s']:.3f} s (least disturbed; median "
            f"{res[key]['median_s']:.3f}) → {met(res['targets'][key])}"
        )
    return lines


if __name__ == "__main__":
    print("\n".join(summary_lines(run())))
