"""What the harness decides, not the models: its entries of the parameter file and the start check.

- :class:`HarnessPolicy`: the preview the harness runs the DMPC with (docs/model.md §5,
  docs/interfaces.md §2: ``harness_preview_samples`` in ``[dmpc]``) and the scoring
  constants of docs/model.md §6 (``[experiments]``): E1's settling band and the guard before
  the next move, E3's averaging window and its σ factor. :mod:`harness.metrics` scores
  with them.
- :func:`start_offsets`: a reference whose first pose is away from the stage (more than
  :data:`START_OFFSET_SIGMAS` σ of the sensor noise, docs/model.md §4) makes the harness warn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controller.references import Reference
from ..plant_model.conventions import POSE_AXES
from ..plant_model.parameters import SectionRecord, StageParameters, load_parameters

__all__ = ["HarnessPolicy", "START_OFFSET_SIGMAS", "start_offsets", "shipped_policy"]

# A reference's first pose this many sensor-noise σ (docs/model.md §4) away from the stage's
# initial pose (home) on an axis "starts away from the stage" (the harness warns).
START_OFFSET_SIGMAS = 3.0


@dataclass(frozen=True)
class HarnessPolicy(SectionRecord):
    """The harness's entries: the default DMPC preview L (samples), E1's settling band
    (fraction of the step) and the unscored guard before the next move (s), E3's
    averaging window (s) and the σ factor that makes a step distinguishable."""

    harness_preview_samples: int
    e1_settle_band: float
    e1_settle_guard_s: float
    e3_window_s: float
    e3_sigma_factor: float


def shipped_policy() -> HarnessPolicy:
    """The shipped parameter file's policy (the default of the scoring functions)."""
    return HarnessPolicy.of(load_parameters())


def start_offsets(
    reference: Reference, params: StageParameters, start_pose: tuple[float, ...] = (0.0,) * 6
) -> tuple[dict[str, float], tuple[str, ...]]:
    """r(0) − the stage's initial pose per axis, and the axes where it exceeds 3σ of the sensor noise.

    σ per axis is the parameter file's ``noise_sigma`` (docs/model.md §4); the threshold is
    :data:`START_OFFSET_SIGMAS` σ.
    """
    offset = reference(0.0) - np.asarray(start_pose, dtype=float)
    limit = START_OFFSET_SIGMAS * np.asarray(params.sensor.noise_sigma, dtype=float)
    offsets = {a: float(offset[j]) for j, a in enumerate(POSE_AXES)}
    away = tuple(a for j, a in enumerate(POSE_AXES) if abs(offset[j]) > limit[j])
    return offsets, away
