"""Benchmark: DMPC.step µs per call on the linear plant (docs/model.md §5; docs/interfaces.md §8).

``run() -> dict``: median / p99 / max µs of fast-path steps (solver_status 0) and of OSQP
steps (1-3) separately, for

- ``circle``: an E5-like circle, x = 2.5 µm cos 2πt, y = 2.5 µm sin 2πt (fast path),
- ``step``: a 5 µm X step that drives legs 2/3 to their limits (OSQP nearly every step),
- ``*_qp_every_step``: the same runs with ``force_qp`` (OSQP at every step), side by side.

``python bench/bench_dmpc.py`` prints them. A benchmark, never a timed assertion; each run
checks that no step failed (solver_status 3) so a failed solve never counts as a fast one.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.settings import DMPCSettings
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import load_parameters


def _stats(t: np.ndarray) -> dict:
    if t.size == 0:
        return {"n": 0}
    return {
        "n": int(t.size),
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "max_us": float(np.max(t)),
    }


def _references(kind: str, steps: int, Ts: float) -> list[np.ndarray]:
    if kind == "circle":
        return [
            np.array([2.5e-6 * math.cos(2 * math.pi * k * Ts), 2.5e-6 * math.sin(2 * math.pi * k * Ts), 0, 0, 0, 0])
            for k in range(steps)
        ]
    return [np.array([5e-6 if k >= 100 else 0.0, 0, 0, 0, 0, 0]) for k in range(steps)]


def _one(kind: str, steps: int, preview: int, force_qp: bool) -> dict:
    p = load_parameters()
    st = DMPCSettings.from_parameters(p, amplifier_in_model=False, preview_samples=preview, force_qp=force_qp)
    c = DMPC(p, st)
    d = StageDynamics(p).discrete(st.sample_time)
    Ad, Bd, vb = d.Ad, d.Bd, p.actuator.V_bias
    refs = _references(kind, steps, st.sample_time)
    x = np.zeros(12)
    for r in refs[:200]:  # warm-up
        c.step(r, x[:6])
    c.reset()
    t = np.empty(steps)
    codes = np.empty(steps, dtype=int)
    iters = np.empty(steps, dtype=int)
    clock = time.perf_counter_ns
    step = c.step
    for k, r in enumerate(refs):
        q = x[:6].copy()
        t0 = clock()
        u = step(r, q)
        t[k] = clock() - t0
        codes[k] = c.solver_status
        iters[k] = c.qp_iterations
        x = Ad @ x + Bd @ (u - vb)
    if np.any(codes == 3):
        raise RuntimeError(f"{kind}: {int(np.sum(codes == 3))} failed solves")
    t /= 1e3
    return {
        "fast_path": _stats(t[codes == 0]),
        "osqp": _stats(t[codes > 0]),
        "osqp_share": float(np.mean(codes > 0)),
        "inaccurate_steps": int(np.sum(codes == 2)),
        "qp_iterations_median": float(np.median(iters[codes > 0])) if np.any(codes > 0) else 0.0,
    }


def run(steps: int = 20000, preview: int = 0) -> dict:
    """Time the four runs (see module docstring); µs per ``DMPC.step`` call."""
    out = {}
    for kind in ("circle", "step"):
        out[kind] = _one(kind, steps, preview, False)
        out[f"{kind}_qp_every_step"] = _one(kind, steps, preview, True)
    return out


if __name__ == "__main__":
    print(json.dumps({"preview_0": run(), "preview_10": run(preview=10)}, indent=1))
