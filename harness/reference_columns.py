"""The run's time-series file with honest reference columns (docs/running.md §2).

The Trajectory FMU outputs r(t_k + L·h) at step k, the led value the controller reads
(docs/interfaces.md §2). In ``timeseries.csv`` (or ``.arrows`` / ``.parquet``) that
output is recorded under its own name, ``trajectory.<axis>_ref_led``, and
``trajectory.<axis>_ref`` holds r(t_k), the reference the metrics score against, from
the same reference the scorer samples. Re-scoring the file from its columns (max |r − y|
over the printed window, over the reference's range) then reproduces ``metrics.json``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..controller.references import Reference
from ..plant_model.conventions import POSE_REF

__all__ = ["LED_SUFFIX", "ReferenceColumns", "honest_columns"]

LED_SUFFIX = "_led"


def _led_positions(columns: Sequence[str], component: str) -> list[int]:
    names = [f"{component}.{n}" for n in POSE_REF]
    return [columns.index(n) for n in names] if all(n in columns for n in names) else []


def honest_columns(columns: Sequence[str], component: str = "trajectory") -> tuple[list[str], list[int], list[int]]:
    """The file's columns, where the recorded columns go in them, and where r(t) goes.

    Without the six reference outputs of ``component`` the columns stay as recorded.
    """
    led = _led_positions(columns, component)
    if not led:
        return list(columns), list(range(len(columns))), []
    out: list[str] = []
    placed: list[int] = []
    first = led[0]
    reference_at = []
    for i, name in enumerate(columns):
        if i == first:
            reference_at = list(range(len(out), len(out) + len(POSE_REF)))
            out += [f"{component}.{n}" for n in POSE_REF]
        placed.append(len(out))
        out.append(name + LED_SUFFIX if i in led else name)
    return out, placed, reference_at


class ReferenceColumns:
    """A recorder sink: each block with r(t) added (:func:`honest_columns`), handed to ``writer``."""

    def __init__(self, writer, reference: Reference, placed: Sequence[int], reference_at: Sequence[int]) -> None:
        self.writer = writer
        self.reference = reference
        self.placed = np.asarray(placed, dtype=np.intp)
        self.reference_at = np.asarray(reference_at, dtype=np.intp)
        self.width = len(placed) + len(reference_at)

    def write(self, block: np.ndarray) -> None:
        if not self.reference_at.size:
            self.writer.write(block)
            return
        out = np.empty((block.shape[0], self.width), order="F")
        out[:, self.placed] = block
        out[:, self.reference_at] = self.reference.sample(block[:, 0])
        self.writer.write(out)

    def close(self) -> None:
        self.writer.close()
