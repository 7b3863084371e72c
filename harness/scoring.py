"""Score a recorded run with :mod:`harness.metrics`: as its blocks arrive, in memory, or from a file.

The master's rows hold the FMUs' outputs at t_k; the reference r(t_k) comes from the
reference library at the same times (never the led output the controller read,
docs/interfaces.md §2). :class:`BlockScorer` is a recorder sink (:mod:`harness.recorder`):
it scores the blocks the recorder hands it, never reading the file back. Tracking runs
are accumulated block by block, so a minute at 10 kHz is scored with flat memory (the
formulas of :func:`harness.metrics.axis_errors`, sums of squares added per block); the
other kinds keep the time and pose columns and are scored whole at the end.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..controller.references import Reference
from ..plant_model.conventions import POSE_AXES
from .metrics import score
from .policy import HarnessPolicy
from .recorder import KeepRows
from .timeseries import iter_blocks

__all__ = ["BlockScorer", "score_rows", "score_csv", "pose_columns"]


def pose_columns(columns: list[str], plant: str = "plant") -> tuple[list[int], list[int]]:
    """Indices of the measured and the true pose columns of ``plant``."""
    try:
        meas = [columns.index(f"{plant}.{a}_meas") for a in POSE_AXES]
        true = [columns.index(f"{plant}.{a}") for a in POSE_AXES]
    except ValueError as exc:
        raise ValueError(f"the recorded columns lack the plant's pose ({exc})") from exc
    return meas, true


def score_rows(
    reference: Reference,
    columns: list[str],
    rows: np.ndarray,
    window_start: float | None,
    policy: HarnessPolicy | None = None,
) -> dict:
    """Score in-memory rows (time first); ``policy`` as :func:`harness.metrics.score`."""
    meas, true = pose_columns(columns)
    t = rows[:, 0]
    arrays = {"t": t, "reference": reference.sample(t), "pose_measured": rows[:, meas], "pose_true": rows[:, true]}
    return score(reference, arrays, window_start, policy)


class _Tracking:
    """Running max / sum of squares / range per axis of a tracking reference."""

    def __init__(self, reference: Reference, meas: list[int], true: list[int], window_start: float) -> None:
        self.reference, self.meas, self.true, self.w = reference, meas, true, window_start
        self.n = 0
        self.t_last: float | None = None
        self.acc = {
            a: {"n": 0, "max_m": 0.0, "ss_m": 0.0, "max_t": 0.0, "ss_t": 0.0, "lo": math.inf, "hi": -math.inf}
            for a in POSE_AXES
        }

    def write(self, rows: np.ndarray) -> None:
        if not rows.shape[0]:
            return
        t = rows[:, 0]
        r = self.reference.sample(t)
        mask = t >= self.w
        self.n += t.size
        self.t_last = float(t[-1])
        for j, a in enumerate(POSE_AXES):
            s = self.acc[a]
            s["lo"], s["hi"] = min(s["lo"], float(r[:, j].min())), max(s["hi"], float(r[:, j].max()))
            if mask.any():
                em = np.abs(r[mask, j] - rows[mask, self.meas[j]])
                et = np.abs(r[mask, j] - rows[mask, self.true[j]])
                s["n"] += int(mask.sum())
                s["max_m"], s["max_t"] = max(s["max_m"], float(em.max())), max(s["max_t"], float(et.max()))
                s["ss_m"] += float(np.sum(em**2))
                s["ss_t"] += float(np.sum(et**2))

    def result(self) -> dict[str, Any]:
        axes: dict[str, dict[str, float | None]] = {}
        reasons = []
        for j, a in enumerate(POSE_AXES):
            s = self.acc[a]
            ptp = (s["hi"] - s["lo"]) if self.n else 0.0
            entry: dict[str, float | None] = dict.fromkeys(_ENTRIES)
            entry["range"] = float(ptp)
            if s["n"]:
                entry["max_error"], entry["rms_error"] = s["max_m"], math.sqrt(s["ss_m"] / s["n"])
                entry["max_error_true"], entry["rms_error_true"] = s["max_t"], math.sqrt(s["ss_t"] / s["n"])
                if j in self.reference.moving_axes and ptp > 0:
                    entry["max_error_pct"] = 100.0 * s["max_m"] / ptp
                    entry["max_error_true_pct"] = 100.0 * s["max_t"] / ptp
            else:
                end = f"{self.t_last} s" if self.t_last is not None else "no samples"
                reasons.append(f"{a}: no sample in the error window t ≥ {self.w:g} s (run ends at {end})")
            axes[a] = entry
        return {
            "scenario": self.reference.name,
            "window_start_s": self.w,
            "axes": axes,
            "reason": "; ".join(reasons) or None,
        }


_ENTRIES = (
    "max_error",
    "rms_error",
    "range",
    "max_error_pct",
    "max_error_true",
    "max_error_true_pct",
    "rms_error_true",
)


class BlockScorer:
    """A recorder sink that scores the run from the blocks it is handed (docs/interfaces.md §6).

    ``window_start`` None: the reference's first period (0 without one), as
    :func:`harness.metrics.score`, and its ``policy`` (None: the shipped file's).
    :meth:`result` after the recorder is closed.
    """

    def __init__(
        self,
        reference: Reference,
        columns: list[str],
        window_start: float | None,
        policy: HarnessPolicy | None = None,
    ) -> None:
        self.reference = reference
        self.window_start = window_start
        self.policy = policy
        meas, true = pose_columns(columns)
        self._columns = ["time", *(columns[i] for i in meas), *(columns[i] for i in true)]
        if reference.kind == "tracking":
            w = float(window_start if window_start is not None else (reference.period_s or 0.0))
            self._sink: Any = _Tracking(reference, meas, true, w)
        else:
            self._sink = KeepRows([0, *meas, *true])

    def write(self, block: np.ndarray) -> None:
        self._sink.write(block)

    def close(self) -> None:
        return None

    def result(self) -> dict[str, Any]:
        if isinstance(self._sink, _Tracking):
            return self._sink.result()
        rows = self._sink.array(len(self._columns))
        return score_rows(self.reference, self._columns, rows, self.window_start, self.policy)


def score_csv(
    reference: Reference, path: str | Path, window_start: float | None, policy: HarnessPolicy | None = None
) -> dict[str, Any]:
    """Score a recorded time-series file (CSV, Arrow stream or Parquet) block by block."""
    scorer: BlockScorer | None = None
    for columns, block in iter_blocks(Path(path)):
        if scorer is None:
            scorer = BlockScorer(reference, columns, window_start, policy)
        scorer.write(block)
    if scorer is None:
        raise ValueError(f"{path}: no recorded rows to score")
    return scorer.result()
