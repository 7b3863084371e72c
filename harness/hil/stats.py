"""Statistics of a HIL run: timing percentiles, tracking error, the trace CSV, the JSON file.

- Timing (µs): *step time* is from the start of a period's work to its datagram sent;
  *loop jitter* is how late a period's work started against the absolute schedule
  (0 = on time); a *deadline miss* is a period whose work ended after the next period
  should have started.
- Tracking (controller side, SI): each pose sample the plant sent, against r at that
  sample's own simulated time (:func:`pose_times`; the reference is local, the pose comes
  over the link, docs/interfaces.md §7), per axis max and RMS, over the periods the bridge was
  running, after the reference's first period if the run is longer than that, else over
  the whole run; and, as ``stage6dof run`` prints it, the max error in % of the
  reference's range over the running samples (``max_error_pct``, moving axes only).
- The JSON file holds no NaN (``null`` instead, docs/interfaces.md §6).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ...controller.references import Reference
from ...plant_model.conventions import POSE_AXES
from ..jsonio import write_json

__all__ = ["pose_times", "tracking_errors", "write_json", "write_trace"]


def pose_times(peer_seq: np.ndarray, running: np.ndarray, step_s: float) -> np.ndarray:
    """The simulated time of the pose held at each period (NaN where it is not a new sample).

    The plant sends one datagram per step, so its sequence number counts its steps: the
    pose in datagram ``s`` is the pose at t = (s − offset)·h, with ``offset`` the usual
    distance between the peer's sequence and our period (one sample of delay when the
    link keeps time; the most frequent value of ``peer_seq − period``). A period that
    holds the same datagram as the one before, or none, gets NaN: each plant sample is
    scored once, against r at its own time, so a stall of the link (stale datagrams)
    shows as missing samples, not as a tracking error.
    """
    seq = np.asarray(peer_seq, dtype=np.int64)
    ok = np.asarray(running, dtype=bool) & (seq >= 0)
    t = np.full(seq.size, np.nan)
    if not ok.any():
        return t
    j = np.arange(seq.size)
    values, counts = np.unique(seq[ok] - j[ok], return_counts=True)
    offset = int(values[np.argmax(counts)])  # in the usual case period j holds the pose at t_j
    new = ok.copy()
    new[1:] &= seq[1:] != seq[:-1]
    t[new] = (seq[new] - offset) * step_s
    return t


def tracking_errors(
    reference: Reference, times: np.ndarray, poses: np.ndarray, running: np.ndarray, window_start_s: float | None = None
) -> dict[str, Any]:
    """Per-axis max and RMS of r(t) − pose over ``running`` rows in the error window (SI)."""
    t = np.asarray(times, dtype=float)
    if t.size == 0:
        return {"window_start_s": None, "samples": 0, "axes": None, "reason": "no step ran"}
    if window_start_s is None:
        period = reference.period_s
        last = np.nanmax(t) if np.isfinite(t).any() else 0.0
        window_start_s = float(period) if period is not None and last > period else 0.0
    mask = np.asarray(running, dtype=bool) & np.isfinite(t) & (t >= window_start_s)
    if not mask.any():
        return {
            "window_start_s": window_start_s,
            "samples": 0,
            "axes": None,
            "reason": f"no running step at t >= {window_start_s:g} s",
        }
    err = reference.sample(t[mask]) - np.asarray(poses)[mask]
    ran = np.asarray(running, dtype=bool) & np.isfinite(t)
    span = np.ptp(reference.sample(t[ran]), axis=0)
    axes = {}
    for j, a in enumerate(POSE_AXES):
        e = float(np.max(np.abs(err[:, j])))
        pct = 100.0 * e / float(span[j]) if j in reference.moving_axes and span[j] > 0 else None
        axes[a] = {
            "max_error": e,
            "rms_error": float(np.sqrt(np.mean(err[:, j] ** 2))),
            "range": float(span[j]),
            "max_error_pct": pct,
        }
    return {"window_start_s": float(window_start_s), "samples": int(mask.sum()), "axes": axes, "reason": None}


def write_trace(path: str | Path, columns: list[str], rows: np.ndarray) -> None:
    """The recorded trace (``--record``): one row per period, ``repr`` values (exact round trip)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", encoding="utf-8", newline="") as f:
        f.write(",".join(columns) + "\n")
        for r in rows.reshape(-1, len(columns)).tolist():
            f.write(",".join(map(repr, r)) + "\n")
