"""Calibration routine and the shipped file against the paper's targets (docs/model.md §3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stage6dof.plant_model.calibration import TARGETS, calibrate, fit_exact_rows, main, residuals
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import load_parameters

SHIPPED = load_parameters()
EXACT_ROWS = ("m_z", "I_x", "I_y", "k_ja", "k_t", "k_c_out", "k_jz")
TABLE_I_HZ = [323.31, 323.33, 526.4, 677.75, 1120.1, 1120.3]


@pytest.fixture(scope="module")
def fitted():
    return calibrate(SHIPPED)


def _meets_targets(p) -> None:
    np.testing.assert_allclose(StageDynamics(p, with_peas=False).mode_frequencies_hz, TABLE_I_HZ, rtol=0.01)
    np.testing.assert_allclose(StageDynamics(p).strokes(), TARGETS["strokes"], rtol=0.10)


def test_shipped_file_meets_targets() -> None:
    _meets_targets(SHIPPED)


def test_exact_rows_reproduce_the_shipped_file() -> None:
    q = fit_exact_rows(SHIPPED)
    for name in EXACT_ROWS:
        assert q.value(name) == pytest.approx(SHIPPED.value(name), rel=1e-3), name
    assert (
        q.geometry.r == SHIPPED.geometry.r
        and q.geometry.Tz == SHIPPED.geometry.Tz
        and q.actuator.k_amp == SHIPPED.actuator.k_amp
    )
    hinge = StageDynamics(q, with_peas=False).mode_frequencies_hz
    np.testing.assert_allclose(hinge[[0, 2, 3, 4]], [323.32, 526.4, 677.75, 1120.2], rtol=1e-9)
    assert StageDynamics(q).strokes()[5] == pytest.approx(13.2e-6, rel=1e-9)


def test_least_squares_fit(fitted) -> None:
    _meets_targets(fitted)
    assert fitted.geometry.r == pytest.approx(0.0375, rel=0.005)
    assert fitted.geometry.Tz == pytest.approx(0.0897, rel=0.005)
    assert fitted.actuator.k_amp[0] == pytest.approx(0.770, rel=0.005)
    assert fitted.actuator.k_amp[1] == fitted.actuator.k_amp[2] == pytest.approx(0.570, rel=0.005)
    assert fitted.actuator.k_amp[3:] == SHIPPED.actuator.k_amp[3:]
    res = np.expm1(residuals(fitted))
    assert np.max(np.abs(res[:5])) == pytest.approx(0.046, abs=0.003)  # spec: ±4.6 %
    assert abs(res[5]) < 1e-9
    # geometry-independent exact rows equal the shipped ones; the others follow r and Tz
    for name in ("m_z", "k_jz", "k_c_out"):
        assert fitted.value(name) == pytest.approx(SHIPPED.value(name), rel=1e-3), name
    assert fitted.stiffness.k_ja == pytest.approx(
        SHIPPED.stiffness.k_ja * (SHIPPED.geometry.r / fitted.geometry.r) ** 2, rel=1e-3
    )
    assert fitted.sources["r"] == "fitted"


def test_written_file_loads(tmp_path: Path, fitted, capsys) -> None:
    out = tmp_path / "fitted.toml"
    assert main(["--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    p = load_parameters(out)
    assert p.value_dict() == fitted.value_dict()
    assert p.sources["k_t"] == "fitted" and p.units["k_t"] == "N/m"
    _meets_targets(p)
    out2 = tmp_path / "exact.toml"
    assert main(["--out", str(out2), "--keep-geometry"]) == 0
    assert load_parameters(out2).geometry.r == SHIPPED.geometry.r
