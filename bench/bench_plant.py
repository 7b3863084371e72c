"""Benchmark: StagePlant.step µs per call, every realism effect on, step 1e-4 s (docs/interfaces.md §8).

``run() -> dict`` (median / p99 / max µs); ``python bench/bench_plant.py`` prints them.
A benchmark, never a timed assertion.
"""

from __future__ import annotations

import math
import time

import numpy as np

from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant


def run(steps: int = 20000, step_s: float = 1.0e-4, overrides: str | None = None) -> dict:
    """Time ``steps`` plant steps on a 1 kHz ±20 V sine about bias (all effects on by default)."""
    p = load_parameters(overrides=overrides)
    plant = StagePlant(p, seed=0)
    phase = np.arange(6) * (2 * math.pi / 6)
    cmds = [(p.actuator.V_bias + 20.0 * np.sin(2 * math.pi * 1000.0 * k * step_s + phase)) for k in range(steps)]
    for c in cmds[:200]:  # warm-up (plans, caches)
        plant.step(c, step_s)
    t = np.empty(steps)
    clock = time.perf_counter_ns
    step = plant.step
    for k, c in enumerate(cmds):
        t0 = clock()
        step(c, step_s)
        t[k] = clock() - t0
    t *= 1e-3
    return {
        "step_s": step_s,
        "steps": steps,
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "max_us": float(np.max(t)),
    }


if __name__ == "__main__":
    for label, ov in (
        ("all effects on", None),
        (
            "realism off",
            "hysteresis = false\ncreep = false\n"
            "amplifier = false\nnoise = false\nquantisation = false\nmisalignment = false",
        ),
    ):
        r = run(overrides=ov)
        print(
            f"StagePlant.step, {label}, step {r['step_s']:g} s: median {r['median_us']:.2f} µs, "
            f"p99 {r['p99_us']:.2f} µs, max {r['max_us']:.1f} µs ({r['steps']} steps)"
        )
    r = run(steps=2000, step_s=1e-3)
    print(
        f"StagePlant.step, all effects on, step 1e-3 s (10 sub-steps): median {r['median_us']:.2f} µs, "
        f"p99 {r['p99_us']:.2f} µs"
    )
