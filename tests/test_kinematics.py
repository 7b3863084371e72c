"""Kinematics: T, its closed-form inverse, and the small-angle approximation (docs/model.md §1)."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.plant_model.kinematics import exact_position, leg_matrix, leg_matrix_inverse, small_angle_position
from stage6dof.plant_model.parameters import load_parameters

P = load_parameters()


def test_inverse_closed_form() -> None:
    T, Ti = leg_matrix(P), leg_matrix_inverse(P)
    np.testing.assert_allclose(T @ Ti, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(Ti @ T, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(Ti, np.linalg.inv(T), rtol=1e-10, atol=1e-10)


def test_determinant() -> None:
    assert np.linalg.det(leg_matrix(P)) == pytest.approx(27 * P.geometry.R**2 * P.geometry.r / 4, rel=1e-10)
    q = P.with_values(R=0.05, r=0.03)
    assert np.linalg.det(leg_matrix(q)) == pytest.approx(27 * 0.05**2 * 0.03 / 4, rel=1e-10)


def test_TtT_x_thetay_entries_are_minus_three_halves_Tz() -> None:
    """Spec §1: entries (1,5), (5,1) of TᵀT (1-based, x … θy) are −3Tz/2 (the paper has +)."""
    TtT = leg_matrix(P).T @ leg_matrix(P)
    assert TtT[0, 4] == pytest.approx(-1.5 * P.geometry.Tz, rel=1e-12)
    assert TtT[4, 0] == pytest.approx(-1.5 * P.geometry.Tz, rel=1e-12)
    assert TtT[1, 3] == pytest.approx(1.5 * P.geometry.Tz, rel=1e-12)  # y-θx: the same coupling, other sign


def _residual(eps: float) -> float:
    # a 1 µm / 1 µrad pose scaled by eps
    Px, Py, Pz, tx, ty = 1e-6 * eps, -0.7e-6 * eps, 0.5e-6 * eps, 1e-6 * eps, -0.8e-6 * eps
    exact = exact_position(Px, Py, Pz, tx, ty, P.geometry.Tz)
    small = small_angle_position(Px, Py, Pz, tx, ty, P.geometry.Tz)
    return float(np.max(np.abs(exact - small)))


def test_small_angle_agrees_to_second_order() -> None:
    r1, r2 = _residual(1.0), _residual(2.0)
    eps2 = 1e-12  # (1 µm)·(1 µrad) and Tz·(1 µrad)² scale
    assert 0 < r1 <= 5 * eps2
    assert r2 / r1 == pytest.approx(4.0, rel=0.02)
    # T's first-order form: x = P_x + Tz θy, y = P_y − Tz θx, so the pose (x, y, θx, θy) maps
    # to the in-plane stage's translations exactly as eq (4) says
    q = np.array([1e-6, 2e-6, 0.0, 3e-6, -2e-6, 0.0])
    T = leg_matrix(P)
    assert T[0] @ q == pytest.approx(q[1] + P.geometry.Tz * q[3])
