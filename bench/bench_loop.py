"""Benchmark: the closed loop Trajectory → DMPC → StagePlant through our master, beside its floors.

Three loops, interleaved ``repeats`` times in one process (the machine is noisy: only
side-by-side figures are compared):

- ``master``: harness.master.Master on build_system(RunSpec("e5", "dmpc", preview=10,
  duration_s=3.0)) — 30 000 steps of 1e-4 s, every output recorded in memory (the
  master's default);
- ``floor``: the same master on three trivial pass-through FMUs with the same variable
  names (bench/trivial/slaves.py: AdapterSlave subclasses, built with pythonfmu and our
  binary exactly like ours) — what the FMI path alone costs;
- ``direct``: controller.closed_loop.simulate on the library objects (no FMI).

µs per step is ``RunResult.wall_s / steps`` (the direct loop: its wall time / steps),
median over the plain repeats. One extra run of each carries a timestamp hook (the
master's ``on_step``; a wrapper of the controller in the direct loop, ~0.2 µs) for the
per-step median / p99 / max and the process CPU time per step (on a loaded machine wall
time can be 2× CPU time; CPU time shows what the code costs, wall time what a run
takes). Targets (README "Benchmarks"): master ≤ 25 µs/step (≥ 4× real time) and ≤ floor + 1.3 ×
direct.

``run() -> dict``; ``python -m bench.bench_loop`` prints it. Never a timed assertion.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TRIVIAL = ("TrivialTrajectory", "TrivialController", "TrivialPlant")
TARGET_US = 25.0
TARGET_DIRECT_FACTOR = 1.3


def stats_us(t_us: np.ndarray) -> dict[str, float]:
    """median / p99 / max (µs) of per-step times."""
    t_us = np.asarray(t_us, dtype=float)
    return {
        "n": int(t_us.size),
        "median_us": float(np.median(t_us)),
        "p99_us": float(np.percentile(t_us, 99)),
        "max_us": float(np.max(t_us)),
    }


# --------------------------------------------------------------------------------------
# the trivial FMUs


def build_trivial(out_dir: Path) -> list[Path]:
    """Build the three trivial FMUs into ``out_dir`` the way fmus/build.py builds ours.

    The staged package is the project's (``stage6dof_v0_1_0``, identical to our FMUs'
    copy) plus ``bench_trivial.slaves``; our binary replaces pythonfmu's. Run it in a
    process of its own (pythonfmu imports the slave to write the model description).
    """
    from stage6dof.fmus.build import FmuSpec, build_fmu

    src = ROOT / "bench" / "trivial" / "slaves.py"
    specs = [FmuSpec(name, "bench_trivial.slaves", True, (("bench_trivial/slaves.py", src),)) for name in TRIVIAL]
    return [build_fmu(spec, Path(out_dir)) for spec in specs]


def build_trivial_subprocess(out_dir: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "bench.bench_loop", "--build-trivial", str(out_dir)],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"building the trivial FMUs failed:\n{proc.stdout}\n{proc.stderr[-4000:]}")


def trivial_system(fmu_dir: Path, duration_s: float, step_s: float) -> Any:
    from stage6dof.harness.system import Component, SystemDescription
    from stage6dof.plant_model.conventions import GAUSS_SEIDEL

    comps = (
        Component("controller", fmu_dir / "TrivialController.fmu"),
        Component("plant", fmu_dir / "TrivialPlant.fmu"),
        Component("trajectory", fmu_dir / "TrivialTrajectory.fmu"),
    )
    order = ("controller", "plant", "trajectory")
    return SystemDescription(comps, (), step_s, duration_s, GAUSS_SEIDEL, order, True)


# --------------------------------------------------------------------------------------
# the three loops


class _Stamps:
    """Per-step timestamps into a preallocated array (the master's ``on_step``)."""

    def __init__(self, n: int) -> None:
        self.t = np.zeros(n + 1, dtype=np.int64)
        self.clock = time.perf_counter_ns
        self.last = n - 1
        self.cpu = [0.0, 0.0]  # process CPU time at the first and the last step

    def __call__(self, k: int, t: float) -> None:
        self.t[k + 1] = self.clock()
        if k == 0 or k == self.last:
            self.cpu[k != 0] = time.process_time()

    def cpu_us(self) -> float:
        return (self.cpu[1] - self.cpu[0]) / self.last * 1e6

    def per_step_us(self) -> np.ndarray:
        return np.diff(self.t[1:]) * 1e-3  # step k+1 − step k: one whole iteration each


class _StampedController:
    """Wraps a controller for the direct loop; its step records a timestamp first."""

    def __init__(self, inner: Any, n: int) -> None:
        self.inner = inner
        self.stamps = np.zeros(n, dtype=np.int64)
        self.k = 0
        self.initial_output = inner.initial_output

    @property
    def status(self) -> Any:
        return self.inner.status

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def step(self, r: np.ndarray, y: np.ndarray) -> np.ndarray:
        self.stamps[self.k] = time.perf_counter_ns()
        self.k += 1
        return self.inner.step(r, y)


def _master_once(system: Any, hook: bool) -> tuple[float, Any, int]:
    from stage6dof.harness.master import Master

    n = int(round(system.stop_s / system.step_s))
    stamps = _Stamps(n) if hook else None
    res = Master(system, on_step=stamps).run()
    if res.status != "ok":
        raise RuntimeError(f"master run failed: {res.error}")
    per = (stamps.per_step_us(), stamps.cpu_us()) if stamps else None
    return res.wall_s / res.steps * 1e6, per, res.steps


def _direct_once(duration_s: float, preview: int, hook: bool) -> tuple[float, Any, int]:
    from stage6dof.controller.catalogue import scenario_reference
    from stage6dof.controller.closed_loop import simulate
    from stage6dof.controller.dmpc import DMPC
    from stage6dof.controller.settings import DMPCSettings
    from stage6dof.plant_model.parameters import load_parameters
    from stage6dof.plant_model.plant import StagePlant

    p = load_parameters()
    h = p.value("sample_time")
    n = int(round(duration_s / h))
    ctrl: Any = DMPC(p, DMPCSettings.from_parameters(p, preview_samples=preview))
    if hook:
        ctrl = _StampedController(ctrl, n)
    plant, ref = StagePlant(p, seed=0), scenario_reference("e5", p)
    t0, c0 = time.perf_counter(), time.process_time()
    simulate(plant, ctrl, ref, duration_s, h, lead_samples=preview, seed=0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    per = (np.diff(ctrl.stamps) * 1e-3, cpu / n * 1e6) if hook else None
    return wall / n * 1e6, per, n


def run(duration_s: float = 3.0, preview: int = 10, repeats: int = 2) -> dict:
    """The three loops, ``repeats`` plain runs each plus one with a timestamp hook, interleaved."""
    from stage6dof.harness.scenarios import RunSpec, build_system

    real = build_system(RunSpec("e5", "dmpc", preview=preview, duration_s=duration_s))
    tmp = Path(tempfile.mkdtemp(prefix="bench_loop_"))
    try:
        build_trivial_subprocess(tmp)
        floor = trivial_system(tmp, duration_s, real.step_s)
        plain: dict[str, list[float]] = {"master": [], "floor": [], "direct": []}
        per_step: dict[str, Any] = {}
        steps = 0
        for rep in range(repeats + 1):
            hook = rep == repeats
            for name, fn in (
                ("master", lambda h: _master_once(real, h)),
                ("floor", lambda h: _master_once(floor, h)),
                ("direct", lambda h: _direct_once(duration_s, preview, h)),
            ):
                us, per, steps = fn(hook)
                if hook:
                    per_step[name] = per
                else:
                    plain[name].append(us)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    h_us = real.step_s * 1e6
    out: dict[str, Any] = {"duration_s": duration_s, "steps": steps, "preview": preview, "repeats": repeats}
    out["loops"] = {}
    for name in plain:
        mean = statistics.median(plain[name])
        out["loops"][name] = {
            "us_per_step": mean,
            "runs_us": plain[name],
            "realtime_factor": h_us / mean,
            "per_step": stats_us(per_step[name][0]),
            "cpu_us_per_step": per_step[name][1],  # process CPU time / steps, hooked run (less load-sensitive)
        }
    m, f, d = (out["loops"][k]["us_per_step"] for k in ("master", "floor", "direct"))
    budget = f + TARGET_DIRECT_FACTOR * d
    out["targets"] = {
        "abs_us": TARGET_US,
        "abs_ok": m <= TARGET_US,
        "relative_budget_us": budget,
        "relative_ok": m <= budget,
        "master_minus_floor_over_direct": (m - f) / d,
    }
    return out


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--build-trivial":
        for path in build_trivial(Path(sys.argv[2])):
            print(path)
    else:
        print(json.dumps(run(), indent=1))
