"""Statistics of a HIL run: timing percentiles, tracking error, the trace CSV, the JSON file.

- Timing (µs): *step time* is from the start of a period's work to its datagram sent;
  *loop jitter* is how late a period's work started against the absolute schedule
  (0 = on time); a *deadline miss* is a period whose work ended after the next period
  should have started.
- Tracking (controller side, SI): the reference r(t_j) against the pose the controller
  received and used at step j (INTERFACES.md §7: the reference is local, the pose comes
  over the link), per axis max and RMS, over the periods the bridge was running, after
  the reference's first period if the run is longer than that, else over the whole run.
- The JSON file holds no NaN (``null`` instead, INTERFACES.md §6).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.references import AXES, Reference

__all__ = ["tracking_errors", "write_json", "write_trace"]


def tracking_errors(reference: Reference, times: np.ndarray, poses: np.ndarray, running: np.ndarray,
                    window_start_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Per-axis max and RMS of r(t) − pose over ``running`` rows in the error window (SI)."""
    t = np.asarray(times, dtype=float)
    if t.size == 0:
        return {"window_start_s": None, "samples": 0, "axes": None, "reason": "no step ran"}
    if window_start_s is None:
        period = reference.period_s
        window_start_s = float(period) if period is not None and t[-1] > period else 0.0
    mask = np.asarray(running, dtype=bool) & (t >= window_start_s)
    if not mask.any():
        return {"window_start_s": window_start_s, "samples": 0, "axes": None,
                "reason": f"no running step at t >= {window_start_s:g} s"}  # fmt: skip
    err = reference.sample(t[mask]) - np.asarray(poses)[mask]
    axes = {a: {"max_error": float(np.max(np.abs(err[:, j]))), "rms_error": float(np.sqrt(np.mean(err[:, j] ** 2)))}
            for j, a in enumerate(AXES)}  # fmt: skip
    return {"window_start_s": float(window_start_s), "samples": int(mask.sum()), "axes": axes, "reason": None}


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


def write_json(path: str | Path, data: dict) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(p)


def write_trace(path: str | Path, columns: list[str], rows: np.ndarray) -> None:
    """The recorded trace (``--record``): one row per period, ``repr`` values (exact round trip)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", encoding="utf-8", newline="") as f:
        f.write(",".join(columns) + "\n")
        for r in rows.reshape(-1, len(columns)).tolist():
            f.write(",".join(map(repr, r)) + "\n")
