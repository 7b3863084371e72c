"""Kinematics of the serial-parallel stage (paper eqs 1-8, corrected; docs/model.md §1-§2).

Pose order ``q = [x, y, alpha, theta_x, theta_y, z]``, legs ``delta = [d1 … d6]``.
"""

from __future__ import annotations

import numpy as np

from .parameters import StageParameters

__all__ = ["leg_matrix", "leg_matrix_inverse", "radial_matrix", "exact_position", "small_angle_position"]

_S3 = np.sqrt(3.0)


def leg_matrix(p: StageParameters) -> np.ndarray:
    """Inverse kinematics ``delta = T q`` (eq 7; docs/model.md §1)."""
    r, R, Tz = p.geometry.r, p.geometry.R, p.geometry.Tz
    return np.array(
        [
            [0.0, 1.0, r, Tz, 0.0, 0.0],
            [_S3 / 2, -0.5, r, -Tz / 2, -_S3 * Tz / 2, 0.0],
            [-_S3 / 2, -0.5, r, -Tz / 2, _S3 * Tz / 2, 0.0],
            [0.0, 0.0, 0.0, -_S3 * R / 2, R / 2, 1.0],
            [0.0, 0.0, 0.0, _S3 * R / 2, R / 2, 1.0],
            [0.0, 0.0, 0.0, 0.0, -R, 1.0],
        ]
    )


def leg_matrix_inverse(p: StageParameters) -> np.ndarray:
    """Forward kinematics ``q = T⁻¹ delta`` in closed form (docs/model.md §1; det T = 27 R² r / 4)."""
    r, R, Tz = p.geometry.r, p.geometry.R, p.geometry.Tz
    return np.array(
        [
            [0.0, 1 / _S3, -1 / _S3, Tz / (3 * R), Tz / (3 * R), -2 * Tz / (3 * R)],
            [2 / 3, -1 / 3, -1 / 3, Tz / (_S3 * R), -Tz / (_S3 * R), 0.0],
            [1 / (3 * r), 1 / (3 * r), 1 / (3 * r), 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, -1 / (_S3 * R), 1 / (_S3 * R), 0.0],
            [0.0, 0.0, 0.0, 1 / (3 * R), 1 / (3 * R), -2 / (3 * R)],
            [0.0, 0.0, 0.0, 1 / 3, 1 / 3, 1 / 3],
        ]
    )


def radial_matrix(p: StageParameters) -> np.ndarray:
    """``T_t``: radial in-plane hinge deflections per pose (docs/model.md §2; the paper omits it)."""
    Tz = p.geometry.Tz
    return np.array(
        [
            [1.0, 0.0, 0.0, 0.0, -Tz, 0.0],
            [-0.5, -_S3 / 2, 0.0, -_S3 * Tz / 2, Tz / 2, 0.0],
            [-0.5, _S3 / 2, 0.0, _S3 * Tz / 2, Tz / 2, 0.0],
        ]
    )


def exact_position(P_x: float, P_y: float, P_z: float, theta_x: float, theta_y: float, Tz: float) -> np.ndarray:
    """Platform origin from the exact homogeneous transform, eq (3), z from nominal height.

    ``P_x, P_y`` are the in-plane stage's translations (eq 5), ``P_z`` the ring's lift;
    ``P_z`` is unrotated (eq 3 as written, docs/model.md §1). Returns ``[x, y, z]`` with the
    nominal height ``Tz`` subtracted from z.
    """
    cx, sx, cy, sy = np.cos(theta_x), np.sin(theta_x), np.cos(theta_y), np.sin(theta_y)
    x = P_x * cy + Tz * sy
    y = P_x * sx * sy + P_y * cx - Tz * sx * cy
    z = -P_x * cx * sy + P_y * sx + Tz * cx * cy + P_z - Tz
    return np.array([x, y, z])


def small_angle_position(P_x: float, P_y: float, P_z: float, theta_x: float, theta_y: float, Tz: float) -> np.ndarray:
    """First-order form of eq (3) that T encodes (eq 4): x = P_x + Tz θy, y = P_y − Tz θx, z = P_z."""
    return np.array([P_x + Tz * theta_y, P_y - Tz * theta_x, P_z])
