"""The exported linear model (plant_model.linear_model): equal to the plant library, named, saved."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from stage6dof.plant_model import linear_model
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.linear_model import SAVED_NAMES
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant

OFF = dict(hysteresis=False, creep=False, amplifier=False, noise=False, quantisation=False, misalignment=False)


def _discrete_response(model, volts: np.ndarray) -> np.ndarray:
    """Outputs y_k of x⁺ = Ad x + Bd u (x_0 = 0), y_k = Cd x_k: row k before the k-th input."""
    d = model.discrete
    x = np.zeros(d.A.shape[0])
    out = np.empty((len(volts), d.C.shape[0]))
    for k, v in enumerate(volts):
        out[k] = d.C @ x
        x = d.A @ x + d.B @ (v - model.V_bias)
    return out


def _plant_response(params, volts: np.ndarray, step_s: float) -> np.ndarray:
    plant = StagePlant(params)
    out = np.empty((len(volts), 12))
    for k, v in enumerate(volts):
        out[k, :6] = plant.pose_true
        out[k, 6:] = plant.leg_elongations
        plant.step(v, step_s)
    return out


@pytest.mark.parametrize(
    ("step_s", "amplifier", "spread"),
    [(1e-4, False, 20.0), (3.5e-4, False, 20.0), (1e-4, True, 0.8), (2.5e-4, True, 0.8)],
)
def test_discrete_model_equals_the_plant_library(step_s, amplifier, spread):
    """Hysteresis, creep, noise off (and the amplifier off, or on within its slew limit): equal to 1e-9."""
    params = load_parameters().with_values(**{**OFF, "amplifier": amplifier})
    rng = np.random.default_rng(3)
    volts = 50.0 + rng.uniform(-spread, spread, (400, 6))
    volts[300:] = 50.0  # and the free response back to home
    model = linear_model(params, step_s=step_s, with_amplifier=amplifier)
    assert model.substeps == int(np.ceil(step_s / 1e-4 - 1e-9))
    lin, lib = _discrete_response(model, volts), _plant_response(params, volts, step_s)
    scale = np.abs(lib).max(axis=0)
    assert scale.min() > 0
    assert np.max(np.abs(lin - lib) / scale) < 1e-9


def test_continuous_eigenfrequencies_are_the_library_modes():
    params = load_parameters()
    modes = StageDynamics(params).mode_frequencies_hz
    for amp, creep in ((False, False), (True, True)):
        model = linear_model(params, with_amplifier=amp, with_creep=creep)
        assert model.eigenfrequencies_hz() == pytest.approx(modes, rel=1e-9)
        n = 12 + 24 * creep + 6 * amp
        assert model.continuous.A.shape == (n, n) and model.discrete.A.shape == (n, n)
        assert len(model.state_names) == len(model.state_units) == n


def test_names_units_and_the_control_statespace():
    params = load_parameters()
    model = linear_model(params)
    assert model.input_names == ("V_1", "V_2", "V_3", "V_4", "V_5", "V_6")
    assert model.output_names[:6] == ("x", "y", "alpha", "theta_x", "theta_y", "z")
    assert model.output_names[6:] == tuple(f"delta_{i}" for i in range(1, 7))
    assert model.state_units[:6] == ("m", "m", "rad", "rad", "rad", "m")
    sys = model.to_control()
    # the continuous model's DC gain is the library's static pose-per-volt matrix (docs/model.md §3)
    assert np.asarray(sys.dcgain())[:6] == pytest.approx(StageDynamics(params).static_gain, rel=1e-9, abs=1e-18)
    assert list(sys.input_labels) == list(model.input_names)
    sysd = model.to_control(discrete=True)
    assert sysd.dt == pytest.approx(1e-4)


def test_saved_models_load_with_the_documented_names(tmp_path):
    model = linear_model(with_amplifier=True)
    mat = scipy.io.loadmat(model.save(tmp_path / "plant.mat"))
    npz = np.load(model.save(tmp_path / "plant.npz"))
    for name in SAVED_NAMES:
        assert name in mat and name in npz.files, name
    for name in ("A", "B", "C", "D", "Ad", "Bd", "Cd", "Dd"):
        assert np.array_equal(mat[name], npz[name])
    assert np.array_equal(mat["Ad"], model.discrete.A)
    assert [str(s[0]) for s in mat["state_names"].ravel()] == list(model.state_names)
    assert list(npz["output_units"]) == list(model.output_units)
    assert float(mat["dt"].squeeze()) == pytest.approx(1e-4) and bool(npz["with_amplifier"])
    assert str(npz["parameter_file_sha256"]) == model.parameter_file_sha256
    with pytest.raises(ValueError, match=r"\.npz or \.mat"):
        model.save(tmp_path / "plant.txt")
