"""Benchmark: sweep throughput — runs per minute on 1 and 2 local workers and on a 2-worker
Dask LocalCluster, side by side, and the overhead per run that is not co-simulation.

``run() -> dict``; ``python bench/bench_sweep.py`` prints the table. The same small sweep
(``runs`` × ``duration_s`` of E5, DMPC without preview, one noise seed per run) on each
engine, from a cold start (worker start-up included, as a user sees it). Per run:

- ``cosim_s``: the master's stepping loop (the co-simulation itself);
- ``in_worker_overhead_s``: the rest of the run inside the worker — system check, FMU
  extraction and instantiation, initialisation (the DMPC's design), scoring;
- ``engine_overhead_s``: elapsed × workers / runs − the runs' own wall time: start-up of
  the pool or cluster, dispatch, result transfer and the CSV/parquet writes, per run.

Also the cost of a fresh FMU instance (extract, load, instantiate, initialise) against
``fmi2Reset`` + initialise on a kept one, per FMU: what reusing instances would save.
A benchmark, never a timed assertion.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from stage6dof.harness.sweep.driver import run_sweep  # noqa: E402
from stage6dof.harness.sweep.results import read_parquet  # noqa: E402
from stage6dof.harness.sweep.spec import parse_sweep  # noqa: E402
from stage6dof.plant_model.conventions import FMU_NAMES  # noqa: E402
from stage6dof.plant_model.conventions import fmu_dir as default_fmu_dir  # noqa: E402

ENGINES = (("local", 1), ("local", 2), ("dask", 2))


def _spec(runs: int, duration_s: float, fmu_dir: Path) -> Any:
    doc = {
        "sweep": {"name": "bench", "scenario": "e5", "duration_s": duration_s, "window_start_s": 0.2},
        "controllers": [{"type": "dmpc", "preview": 0}],
        "grid": {"seed": list(range(runs))},
    }
    return parse_sweep(doc, fmu_dir=fmu_dir)


def reuse_cost(fmu_dir: Path | None = None, repeats: int = 5) -> dict[str, dict[str, float]]:
    """ms per fresh instance + init, and per fmi2Reset + init, for each FMU."""
    from fmpy import read_model_description

    from stage6dof.harness.fmu_instance import FmuInstance

    def cycle(inst: FmuInstance) -> None:
        inst.setup(0.0, 1.0)
        inst.enter_initialization()
        inst.exit_initialization()
        inst.terminate()

    out = {}
    for name in FMU_NAMES:
        fmu = (fmu_dir or default_fmu_dir()) / f"{name}.fmu"
        md = read_model_description(str(fmu), validate=False)
        warm = FmuInstance(name, fmu, md)  # first instance: module imports, cached PID tuning
        cycle(warm)
        t0 = time.perf_counter()
        for _ in range(repeats):
            inst = FmuInstance(name, fmu, md)
            cycle(inst)
            inst.close()
        fresh = (time.perf_counter() - t0) / repeats
        t0 = time.perf_counter()
        for _ in range(repeats):
            warm.slave.reset()
            cycle(warm)
        reset = (time.perf_counter() - t0) / repeats
        warm.close()
        out[name] = {"fresh_ms": fresh * 1e3, "reset_ms": reset * 1e3}
    return out


def run(runs: int = 8, duration_s: float = 0.5, fmu_dir: Path | None = None) -> dict[str, Any]:
    """Run the same sweep on each engine; returns the figures per engine and the reuse costs."""
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    spec = _spec(runs, duration_s, fmu_dir)
    results: dict[str, Any] = {"runs": runs, "duration_s": duration_s, "engines": {}}
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        for engine, workers in ENGINES:
            out = Path(tmp) / f"{engine}-{workers}"
            t0 = time.perf_counter()
            summary = run_sweep(spec, out, engine=engine, workers=workers, progress=False, report=False)
            elapsed = time.perf_counter() - t0
            rows = read_parquet(summary.parquet)
            wall = [r["wall_s"] for r in rows]
            cosim = [r["sim_wall_s"] or 0.0 for r in rows]
            results["engines"][f"{engine} × {workers}"] = {
                "elapsed_s": elapsed,
                "runs_per_min": 60.0 * len(rows) / elapsed,
                "ok": sum(r["status"] == "ok" for r in rows),
                "cosim_s": statistics.mean(cosim),
                "in_worker_overhead_s": statistics.mean(w - c for w, c in zip(wall, cosim, strict=True)),
                "engine_overhead_s": elapsed * workers / len(rows) - statistics.mean(wall),
                "real_time_factor": duration_s / statistics.mean(cosim),
            }
    results["reuse"] = reuse_cost(fmu_dir)
    return results


def _table(r: dict[str, Any]) -> str:
    lines = [
        f"sweep throughput: {r['runs']} runs × {r['duration_s']:g} s of E5 (DMPC, preview 0), cold start",
        f"{'engine':<12} {'runs/min':>9} {'elapsed s':>10} {'cosim s/run':>12} {'in-worker s/run':>16} "
        f"{'engine s/run':>13} {'ok':>4}",
    ]
    for name, e in r["engines"].items():
        lines.append(
            f"{name:<12} {e['runs_per_min']:>9.1f} {e['elapsed_s']:>10.1f} {e['cosim_s']:>12.3f} "
            f"{e['in_worker_overhead_s']:>16.3f} {e['engine_overhead_s']:>13.3f} {e['ok']:>4}"
        )
    lines.append("FMU instance per run: fresh (extract, instantiate, init) vs fmi2Reset + init, ms")
    for name, c in r["reuse"].items():
        lines.append(f"  {name:<11} fresh {c['fresh_ms']:7.1f}   reset {c['reset_ms']:7.1f}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(_table(run()))
