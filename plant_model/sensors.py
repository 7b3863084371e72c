"""Pose sensors: misalignment, white noise, quantiser (spec MODEL.md §4; INTERFACES.md §4).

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

Each effect has its switch (``misalignment``, ``noise``, ``quantisation``).
"""

from __future__ import annotations

import numpy as np

from .parameters import StageParameters

__all__ = ["TRANSLATIONS", "ROTATIONS", "misalignment_matrix", "Sensors"]

TRANSLATIONS = (0, 1, 5)
ROTATIONS = (2, 3, 4)


def misalignment_matrix(p: StageParameters) -> np.ndarray:
    """``I + E`` for the parameter set (identity with the ``misalignment`` switch off)."""
    if not p.misalignment or p.misalignment_max == 0.0:
        return np.eye(6)
    rng = np.random.default_rng(p.misalignment_seed)
    U = rng.uniform(-p.misalignment_max, p.misalignment_max, size=(6, 6))
    mask = np.zeros((6, 6), dtype=bool)
    for block in (TRANSLATIONS, ROTATIONS):
        for i in block:
            for j in block:
                mask[i, j] = i != j
    return np.eye(6) + np.where(mask, U, 0.0)


class Sensors:
    """The measurement pipeline's constants and a reference implementation of it."""

    def __init__(self, p: StageParameters) -> None:
        self.mis = misalignment_matrix(p)
        self.sigma = np.asarray(p.noise_sigma, dtype=float) if p.noise else np.zeros(6)
        self.noise = bool(p.noise)
        self.quantisation = bool(p.quantisation)
        self.lsb = 2.0 * np.asarray(p.quant_half_range, dtype=float) / 2.0**p.quant_bits
        self.code_min = -(2.0 ** (p.quant_bits - 1))
        self.code_max = 2.0 ** (p.quant_bits - 1) - 1.0

    def quantise(self, y: np.ndarray) -> np.ndarray:
        """Round to the nearest LSB about home, clipped to the code range (identity if off)."""
        if not self.quantisation:
            return np.array(y, dtype=float)
        codes = np.clip(np.rint(np.asarray(y, dtype=float) / self.lsb), self.code_min, self.code_max)
        return codes * self.lsb

    def measure(self, q_true: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """One output sample of the pipeline; draws six normals from ``rng`` when noise is on."""
        y = self.mis @ np.asarray(q_true, dtype=float)
        if self.noise:
            if rng is None:
                raise ValueError("sensor noise is on: an rng is required")
            y = y + self.sigma * rng.standard_normal(6)
        return self.quantise(y)
