"""Pose sensors: misalignment, white noise, quantiser (docs/model.md §4; docs/interfaces.md §4).

Pipeline, pose order (x, y, α, θx, θy, z), all about home:

    y = Q( (I + E) q_true + σ ⊙ n ),   n ~ N(0, I) drawn once per output sample

- ``E``: fixed misalignment, uniform ±``misalignment_max`` on the off-diagonal entries
  inside the translation block (x, y, z) and inside the rotation block (α, θx, θy), zero
  elsewhere; drawn once from ``misalignment_seed`` (the stage as built): a
  ``numpy.random.default_rng(misalignment_seed).uniform(−m, m, (6, 6))`` masked to those
  entries.
- σ: ``noise_sigma`` per output sample whatever the plant's step (the noise generator is
  the plant's, seeded by its ``seed``).
- ``Q``: round-to-nearest (half to even, ``numpy.rint``) quantiser of ``quant_bits``
  over ±``quant_half_range`` about home: LSB = 2·half_range / 2^bits, codes clipped to
  −2^(bits−1) … 2^(bits−1) − 1 (spec: 0.305 nm, 6.1 nrad, 3.05 nrad).

Each effect has its switch (``misalignment``, ``noise``, ``quantisation``). The plant
fuses the pipeline's linear part into its step plan (:meth:`Sensors.plan_rows`) and
quantises the result (:meth:`Sensors.quantise`).
"""

from __future__ import annotations

import numpy as np

from .parameters import StageParameters

__all__ = ["TRANSLATIONS", "ROTATIONS", "misalignment_matrix", "Sensors"]

TRANSLATIONS = (0, 1, 5)
ROTATIONS = (2, 3, 4)


def misalignment_matrix(p: StageParameters) -> np.ndarray:
    """``I + E`` for the parameter set (identity with the ``misalignment`` switch off)."""
    s = p.sensor
    if not p.realism.misalignment or s.misalignment_max == 0.0:
        return np.eye(6)
    rng = np.random.default_rng(s.misalignment_seed)
    U = rng.uniform(-s.misalignment_max, s.misalignment_max, size=(6, 6))
    mask = np.zeros((6, 6), dtype=bool)
    for block in (TRANSLATIONS, ROTATIONS):
        for i in block:
            for j in block:
                mask[i, j] = i != j
    return np.eye(6) + np.where(mask, U, 0.0)


class Sensors:
    """The measurement pipeline's constants, the rows it adds to the plant's step plan, its quantiser."""

    def __init__(self, p: StageParameters) -> None:
        self.mis = misalignment_matrix(p)
        s, on = p.sensor, p.realism
        self.sigma = np.asarray(s.noise_sigma, dtype=float) if on.noise else np.zeros(6)
        self.noise = bool(on.noise)
        self.quantisation = bool(on.quantisation)
        self.lsb = 2.0 * np.asarray(s.quant_half_range, dtype=float) / 2.0**s.quant_bits
        self.code_min = np.full(6, -(2.0 ** (s.quant_bits - 1)))
        self.code_max = np.full(6, 2.0 ** (s.quant_bits - 1) - 1.0)
        # the sample is formed in LSB units when quantising (one rounding, then × LSB)
        self.scale = 1.0 / self.lsb if self.quantisation else np.ones(6)

    def plan_rows(self, pose_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sample's rows in a step plan: scaled (I + E) times the pose rows, scaled σ on the noise.

        ``pose_rows`` (6 × n) give the pose at the sub-step's end from the plan's input vector.
        """
        scale = self.scale[:, None]
        return scale * (self.mis @ pose_rows), scale * np.diag(self.sigma)

    def quantise(self, y_scaled: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """A sample formed by the plan rows → rounded codes (clipped) × LSB; a copy when quantisation is off."""
        if not self.quantisation:
            if out is None:
                return np.array(y_scaled, dtype=float)
            out[...] = y_scaled
            return out
        codes = np.rint(y_scaled) if out is None else np.rint(y_scaled, out)
        np.minimum(codes, self.code_max, out=codes)
        np.maximum(codes, self.code_min, out=codes)
        np.multiply(codes, self.lsb, out=codes)
        return codes
