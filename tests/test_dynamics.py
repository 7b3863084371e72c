"""Linear dynamics: modes, strokes, gains, damping and the ZOH model (docs/model.md §2, §3)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import load_parameters

P = load_parameters()
DYN = StageDynamics(P)
HINGE = StageDynamics(P, with_peas=False)

TABLE_I_HZ = [323.31, 323.33, 526.4, 677.75, 1120.1, 1120.3]
WITH_PEAS_HZ = [931.5, 931.5, 1956.5, 3060.0, 3060.0, 5084.0]
PAPER_STROKES = [8.2e-6, 10.5e-6, 225e-6, 107e-6, 100e-6, 13.2e-6]
SPEC_MODEL_STROKES = [8.70e-6, 9.78e-6, 207e-6, 113e-6, 101e-6, 13.2e-6]


def test_hinge_only_modes_match_table_I() -> None:
    np.testing.assert_allclose(HINGE.mode_frequencies_hz, TABLE_I_HZ, rtol=0.01)


def test_modes_with_peas() -> None:
    np.testing.assert_allclose(DYN.mode_frequencies_hz, WITH_PEAS_HZ, rtol=0.10)
    np.testing.assert_allclose(DYN.mode_frequencies_hz, WITH_PEAS_HZ, rtol=0.002)  # spec's numbers, tighter


def test_strokes() -> None:
    s = DYN.strokes()
    np.testing.assert_allclose(s, SPEC_MODEL_STROKES, rtol=0.01)
    np.testing.assert_allclose(s, PAPER_STROKES, rtol=0.10)  # docs/model.md §3: each within 10 % with the table


def test_static_leg_gains_before_trims() -> None:
    own = np.diag(DYN.T @ DYN.static_gain) / np.array(P.actuator.k_amp)
    np.testing.assert_allclose(own[:3], 0.136e-6, rtol=0.005)
    np.testing.assert_allclose(own[3:], 0.132e-6, rtol=0.005)


def test_leg1_ten_volts_static() -> None:
    q = DYN.static_gain @ np.array([10.0, 0, 0, 0, 0, 0])
    assert q[2] == pytest.approx(8.98e-6, rel=0.002)
    assert q[1] == pytest.approx(0.652e-6, rel=0.002)
    assert np.max(np.abs(q[[0, 3, 4, 5]])) < 1e-12


@pytest.mark.parametrize("dt", [1e-5, 1e-4, 1e-3])
def test_zoh_equals_cont2discrete(dt: float) -> None:
    A, B = DYN.continuous
    Ad_ref, Bd_ref, *_ = scipy.signal.cont2discrete((A, B, np.eye(12), np.zeros((12, 6))), dt, method="zoh")
    m = DYN.discrete(dt)
    np.testing.assert_allclose(m.Ad, Ad_ref, rtol=1e-9, atol=1e-9 * np.abs(Ad_ref).max())
    np.testing.assert_allclose(m.Bd, Bd_ref, rtol=1e-9, atol=1e-9 * np.abs(Bd_ref).max())
    assert DYN.discrete(dt) is m  # cached


@pytest.mark.parametrize("dt", [1e-5, 1e-4, 1e-3])
def test_discrete_dc_gain(dt: float) -> None:
    m = DYN.discrete(dt)
    C = np.hstack([np.eye(6), np.zeros((6, 6))])
    dc = C @ np.linalg.solve(np.eye(12) - m.Ad, m.Bd)
    G = np.linalg.solve(
        DYN.K, DYN.T.T @ np.diag(np.array(P.stiffness.k_s) * np.array(P.actuator.k_amp) * P.actuator.d_e)
    )
    np.testing.assert_allclose(dc, G, rtol=1e-6, atol=1e-6 * np.abs(G).max())
    np.testing.assert_allclose(DYN.static_gain, G, rtol=1e-12, atol=1e-15)


def test_damping_symmetric_and_modal() -> None:
    C = DYN.C
    np.testing.assert_allclose(C, C.T, rtol=1e-12, atol=1e-12 * np.abs(C).max())
    phi = DYN.mode_shapes
    np.testing.assert_allclose(phi.T @ DYN.M @ phi, np.eye(6), atol=1e-10)
    w = 2 * np.pi * DYN.mode_frequencies_hz
    modal = phi.T @ C @ phi
    np.testing.assert_allclose(np.diag(modal), 2 * P.stiffness.zeta * w, rtol=1e-9)
    assert np.max(np.abs(modal - np.diag(np.diag(modal)))) < 1e-9 * np.max(np.diag(modal))
    # every continuous pole has damping ratio ζ
    A, _ = DYN.continuous
    lam = np.linalg.eigvals(A)
    np.testing.assert_allclose(-lam.real / np.abs(lam), P.stiffness.zeta, rtol=1e-6)


def test_stiffness_symmetric() -> None:
    for K in (DYN.K, HINGE.K):
        np.testing.assert_allclose(K, K.T, rtol=1e-12, atol=1e-9)
