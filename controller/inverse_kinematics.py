"""Task-space reference → leg space, the first block of Fig. 6 (docs/model.md §1, §5).

``delta_ref = T r`` with T the small-angle leg matrix of eq (7); the controllers work on
leg-space references and leg-space outputs (``T q_meas``), optionally scaled.
"""

from __future__ import annotations

import numpy as np

from ..plant_model.kinematics import leg_matrix
from ..plant_model.parameters import StageParameters

__all__ = ["LegSpace"]


class LegSpace:
    """The map pose → legs of one parameter set, scaled by ``scale`` (µm: 1e6)."""

    def __init__(self, params: StageParameters, scale: float = 1.0) -> None:
        self.T = leg_matrix(params)
        self.scale = float(scale)
        self.matrix = self.scale * self.T

    def __call__(self, pose) -> np.ndarray:
        """``scale · T pose`` for one pose (6,) or a batch (..., 6)."""
        return np.asarray(pose, float) @ self.matrix.T

    def to_pose(self, legs) -> np.ndarray:
        """Inverse map: ``T⁻¹ legs / scale``."""
        return np.linalg.solve(self.matrix, np.asarray(legs, float).T).T
