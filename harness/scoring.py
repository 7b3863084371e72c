"""Score a recorded run (timeseries.csv or in-memory rows) with :mod:`harness.metrics`.

The master's rows hold the FMUs' outputs at t_k; the reference r(t_k) comes from the
reference library at the same times (never the led output the controller read,
INTERFACES.md §2). Tracking runs are scored in chunks, so a minute at 10 kHz is scored
with flat memory (the same formulas as :func:`harness.metrics.axis_errors`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..controller.references import AXES, Reference
from .metrics import score

__all__ = ["score_rows", "score_csv", "pose_columns"]

CHUNK_ROWS = 10_000


def pose_columns(columns: list[str], plant: str = "plant") -> tuple[list[int], list[int]]:
    """Indices of the measured and the true pose columns of ``plant``."""
    try:
        meas = [columns.index(f"{plant}.{a}_meas") for a in AXES]
        true = [columns.index(f"{plant}.{a}") for a in AXES]
    except ValueError as exc:
        raise ValueError(f"the recorded columns lack the plant's pose ({exc})") from exc
    return meas, true


def score_rows(reference: Reference, columns: list[str], rows: np.ndarray, window_start: float | None) -> dict:
    """Score in-memory rows (time first)."""
    meas, true = pose_columns(columns)
    t = rows[:, 0]
    arrays = {"t": t, "reference": reference.sample(t), "pose_measured": rows[:, meas], "pose_true": rows[:, true]}
    return score(reference, arrays, window_start)


def _chunks(path: Path, ncols: int):
    with path.open(encoding="utf-8") as f:
        f.readline()
        while True:
            lines = [line for _, line in zip(range(CHUNK_ROWS), f, strict=False)]
            if not lines:
                return
            yield np.loadtxt(lines, delimiter=",", ndmin=2).reshape(-1, ncols)


def score_csv(reference: Reference, path: str | Path, window_start: float | None) -> dict[str, Any]:
    """Score a timeseries.csv; tracking references in chunks, the others whole."""
    p = Path(path)
    with p.open(encoding="utf-8") as f:
        columns = f.readline().strip().split(",")
    if reference.kind != "tracking":
        from .recorder import read_timeseries

        cols, rows = read_timeseries(p)
        return score_rows(reference, cols, rows, window_start)
    meas, true = pose_columns(columns)
    w = float(window_start if window_start is not None else (reference.period_s or 0.0))
    n = 0
    acc = {
        a: {"n": 0, "max_m": 0.0, "ss_m": 0.0, "max_t": 0.0, "ss_t": 0.0, "lo": math.inf, "hi": -math.inf} for a in AXES
    }
    t_last = None
    for rows in _chunks(p, len(columns)):
        t = rows[:, 0]
        r = reference.sample(t)
        mask = t >= w
        n += t.size
        t_last = t[-1]
        for j, a in enumerate(AXES):
            s = acc[a]
            s["lo"], s["hi"] = min(s["lo"], float(r[:, j].min())), max(s["hi"], float(r[:, j].max()))
            if mask.any():
                em = np.abs(r[mask, j] - rows[mask, meas[j]])
                et = np.abs(r[mask, j] - rows[mask, true[j]])
                s["n"] += int(mask.sum())
                s["max_m"], s["max_t"] = max(s["max_m"], float(em.max())), max(s["max_t"], float(et.max()))
                s["ss_m"] += float(np.sum(em**2))
                s["ss_t"] += float(np.sum(et**2))
    axes: dict[str, dict[str, float | None]] = {}
    reasons = []
    for j, a in enumerate(AXES):
        s = acc[a]
        ptp = (s["hi"] - s["lo"]) if n else 0.0
        entry: dict[str, float | None] = dict.fromkeys(
            (
                "max_error",
                "rms_error",
                "range",
                "max_error_pct",
                "max_error_true",
                "max_error_true_pct",
                "rms_error_true",
            )
        )
        entry["range"] = float(ptp)
        if s["n"]:
            entry["max_error"], entry["rms_error"] = s["max_m"], math.sqrt(s["ss_m"] / s["n"])
            entry["max_error_true"], entry["rms_error_true"] = s["max_t"], math.sqrt(s["ss_t"] / s["n"])
            if j in reference.moving_axes and ptp > 0:
                entry["max_error_pct"] = 100.0 * s["max_m"] / ptp
                entry["max_error_true_pct"] = 100.0 * s["max_t"] / ptp
        else:
            reasons.append(f"{a}: no sample in the error window t ≥ {w:g} s (run ends at {t_last} s)")
        axes[a] = entry
    return {"scenario": reference.name, "window_start_s": w, "axes": axes, "reason": "; ".join(reasons) or None}
