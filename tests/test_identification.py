"""Fitting the parameter file to a stage's recorded data (stage6dof model fit, plant_model.identification).

The synthetic truth (tests/identification_data.py) is recorded through the plant library
with every realism effect on and one sample of input delay; the fit starts from the shipped
file. One fit (the session fixture ``fitted_stage``, through the command line) serves the
accuracy tests here and the FMU tests of tests/test_own_stage_fmus.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.dmpc import DMPC
from stage6dof.harness.cli import main
from stage6dof.plant_model.bouc_wen import BoucWenCoefficients, loop_width
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.excitation import design_excitation
from stage6dof.plant_model.identification import FitError, load_record, make_record
from stage6dof.plant_model.identification.forward import predict
from stage6dof.plant_model.identification.selection import select
from stage6dof.plant_model.kinematics import leg_matrix
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from stage6dof.plant_model.recordfile import DataFileError
from tests.identification_data import DELAY, DelayedPlant, record, write_record

H = 1e-4
NYQUIST = 0.5 / H


def _width(p) -> float:
    v = p.value_dict()
    return loop_width(BoucWenCoefficients(v["bw_alpha"], v["bw_beta"], v["bw_gamma"]), v["V_min"], v["V_max"])


def _gains(p) -> np.ndarray:
    return np.diag(leg_matrix(p) @ StageDynamics(p).static_gain)


@pytest.fixture(scope="module")
def fitted(fitted_stage):
    return fitted_stage


def test_fit_recovers_the_modes_below_nyquist(fitted):
    truth = StageDynamics(fitted.truth).mode_frequencies_hz
    below = truth < 0.95 * NYQUIST
    assert below.sum() == 5  # the α mode (≈ 5 kHz) lies above the data's Nyquist frequency
    fit_err = np.abs(StageDynamics(fitted.fitted).mode_frequencies_hz / truth - 1)[below]
    prior_err = np.abs(StageDynamics(fitted.prior).mode_frequencies_hz / truth - 1)[below]
    assert fit_err.max() < 0.01, fit_err
    assert prior_err.max() > 0.03  # the truth is far enough from the prior for the test to mean something


def test_fit_recovers_the_static_leg_gains(fitted):
    truth = _gains(fitted.truth)
    assert np.abs(_gains(fitted.fitted) / truth - 1).max() < 0.02
    assert np.abs(_gains(fitted.prior) / truth - 1).max() > 0.03


def test_fit_recovers_the_hysteresis_loop_width(fitted):
    truth = _width(fitted.truth)
    assert abs(_width(fitted.fitted) / truth - 1) < 0.10
    assert abs(_width(fitted.prior) / truth - 1) > 0.15


def test_fit_finds_the_input_delay(fitted):
    assert fitted.summary["input_delay_samples"] == DELAY
    costs_differ = fitted.summary["noise_ratio"]["time_domain"]
    assert costs_differ < 1.2  # the residual is the sensor noise: nothing left unmodelled


def test_fitted_plant_predicts_a_held_back_e5_run(fitted):
    """Closed-loop E5 on the truth (another seed); the fitted plant, noise off, replays its volts."""
    truth, prior = fitted.truth, fitted.prior
    loop = simulate(
        DelayedPlant(StagePlant(truth, seed=21)), DMPC(prior), scenario_reference(5, prior), 2.0, H, seed=21
    )
    quiet = fitted.fitted.with_values(noise=False, quantisation=False)
    delay = fitted.summary["input_delay_samples"]
    predicted = record(quiet, loop.volts, H, seed=0, delay=delay)
    rms = np.sqrt(((loop.pose_measured - predicted) ** 2).mean(axis=0))
    sigma = np.asarray(truth.value_dict()["noise_sigma"])
    span = np.ptp(loop.pose_measured, axis=0)
    assert span[0] > 4e-6 and span[1] > 4e-6  # the circle
    assert np.all(rms <= 3 * sigma + 0.005 * span), (rms, 3 * sigma + 0.005 * span)
    prior_rms = np.sqrt(((loop.pose_measured - record(prior.with_values(noise=False), loop.volts, H, 0)) ** 2).mean(0))
    assert np.any(prior_rms > 3 * sigma + 0.005 * span)  # the prior does not


def test_the_fitted_file_marks_its_entries_measured(fitted):
    f, p = fitted.fitted, fitted.prior
    for name in ("k_t", "k_c_in", "k_c_out", "zeta", "bw_alpha", "bw_beta", "bw_gamma", "k_amp", "creep_weight"):
        assert f.sources[name] == "measured", name
        assert "1σ" in f.notes[name]
    for name in ("k_ja", "k_jz", "m_p", "I_x", "R", "Tz", "d_e", "noise_sigma"):
        assert f.sources[name] == p.sources[name] and f.value_dict()[name] == p.value_dict()[name], name
    kept = fitted.summary["kept"]
    assert set(kept) == {"creep_weight_3", "creep_weight_4"}  # τ = 10 s, 100 s against a 3.7 s record
    assert f.value_dict()["creep_weight"][2:] == p.value_dict()["creep_weight"][2:]
    assert "kept from the prior: 3, 4" in f.notes["creep_weight"]


def test_the_fit_report(fitted):
    text = (fitted.out / "fit-report.md").read_text(encoding="utf-8")
    for name in ("k_t", "k_c_in", "k_c_out", "zeta", "bw_alpha", "k_amp_4", "creep_weight_1", "Residuals"):
        assert name in text
    assert "above Nyquist: not observed; follows from k_c_in" in text
    assert (fitted.out / "fit-bode.png").stat().st_size > 10_000
    assert (fitted.out / "fit-time.png").stat().st_size > 10_000
    modes = fitted.summary["modes_hz"]
    assert [m["observed"] for m in modes] == [True] * 5 + [False]
    for name, entry in fitted.summary["fitted"].items():
        assert 0 < entry["rel_std"] < 0.05, name


# --------------------------------------------------------------------------------------
# the forward model and the refusals (no fit)


@pytest.mark.parametrize("step_s", [1e-4, 3e-4])
def test_the_forward_model_is_the_plant_library(step_s):
    params = load_parameters().with_values(noise=False, quantisation=False)
    exc = design_excitation(params, "chirp", legs=(2, 5), duration=0.4, sample_time=step_s)
    pose = record(params, exc.volts, step_s, seed=0, delay=0)
    rec = make_record("chirp", step_s, exc.volts, pose, params)
    pred = predict(params, rec)
    assert np.all(np.abs(pred - pose).max(axis=0) <= 1e-9 * np.abs(pose).max(axis=0) + 1e-18)


def _fit_cli(tmp_path, capsys, volts, *extra):
    path = write_record(tmp_path / "data.csv", H, volts, record(load_parameters(), volts, H, seed=1))
    rc = main(["model", "fit", str(path), "--out", str(tmp_path / "x.toml"), "--quiet", *extra])
    return rc, capsys.readouterr().err


def test_a_data_set_that_does_not_excite_a_leg_is_refused(tmp_path, capsys):
    exc = design_excitation(load_parameters(), "multisine", legs=(1, 2, 3, 5, 6), duration=0.3)
    rc, err = _fit_cli(tmp_path, capsys, exc.volts)
    assert rc == 2
    assert "leg 4 (V_4) is not excited" in err and "k_amp_4" in err and "--fix k_amp_4" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.toml").exists()


def test_the_bouc_wen_entries_need_voltage_reversals(tmp_path, capsys):
    exc = design_excitation(load_parameters(), "multisine", amplitude=2.0, duration=0.3)
    rc, err = _fit_cli(tmp_path, capsys, exc.volts)
    assert rc == 2 and "bw_alpha" in err and "reversals of at least 10 V" in err


def test_an_entry_the_data_cannot_fix_is_refused_when_asked(tmp_path, capsys):
    exc = design_excitation(load_parameters(), "multisine", duration=0.3)
    rc, err = _fit_cli(tmp_path, capsys, exc.volts, "--fit", "k_ja")
    assert rc == 2 and "k_ja: no mode below the data's Nyquist frequency" in err
    with pytest.raises(FitError, match="k_ja and k_c_in cannot both be fitted"):
        select(load_parameters(), fit=["k_ja", "k_c_in"])
    with pytest.raises(FitError, match="did you mean 'bw_alpha'"):
        select(load_parameters(), fix=["bw_alfa"])


def test_records_are_checked(tmp_path):
    p = load_parameters()
    volts = np.full((100, 6), 50.0)
    pose = np.zeros((100, 6))
    bad = volts.copy()
    bad[0, 2] = 47.0
    with pytest.raises(DataFileError, match=r"row 2, V_3 = 47.0 V: a record must start at rest at the bias"):
        make_record("r.csv", H, bad, pose, p)
    saturated = pose.copy()
    saturated[40, 5] = 10e-6
    with pytest.raises(DataFileError, match=r"row 42, z_meas = 1e-05: at the sensors' range limit"):
        make_record("r.csv", H, volts, saturated, p)
    path = write_record(tmp_path / "t.csv", H, volts, pose)
    lines = path.read_text().splitlines()
    lines[10] = "0.0011" + lines[10][lines[10].index(",") :]
    path.write_text("\n".join(lines))
    with pytest.raises(DataFileError, match=r"row 11, column 'time'.*uniformly sampled"):
        load_record(path, p)
    path.write_text(lines[0].replace("z_meas", "z_mea") + "\n" + "\n".join(lines[1:]))
    with pytest.raises(DataFileError, match=r"unknown column 'z_mea' \(did you mean 'z_meas'\?\)"):
        load_record(path, p)


def test_modes_above_nyquist_keep_their_prior_values():
    """At 5 kHz the x/y (≈ 3 kHz) and α modes are not observed: what only they fix keeps its prior value."""
    from stage6dof.plant_model.identification import fit_stage
    from stage6dof.plant_model.identification.summary import mode_rows

    prior = load_parameters().with_values(creep=False)
    v = prior.value_dict()
    truth = prior.with_values(k_t=v["k_t"] * 1.15, k_c_in=v["k_c_in"] * 0.9, k_c_out=v["k_c_out"] * 0.9)
    h = 2e-4
    runs = [design_excitation(prior, "multisine", duration=0.4, sample_time=h)]
    runs.append(design_excitation(prior, "steps", duration=1.8, sample_time=h))
    recs = [make_record(f"r{i}", h, e.volts, record(truth, e.volts, h, seed=i), prior) for i, e in enumerate(runs)]
    result = fit_stage(recs, prior)
    assert set(result.selection.kept) == {"k_t", "k_c_in"}
    why = result.selection.kept["k_t"]
    assert "Nyquist frequency 2500 Hz" in why and "lie above it" in why
    prior_f, truth_f = StageDynamics(prior).mode_frequencies_hz, StageDynamics(truth).mode_frequencies_hz
    fit_f = StageDynamics(result.params).mode_frequencies_hz
    below = fit_f < 0.95 * 2500
    assert below.tolist() == [True, True, True, False, False, False]
    assert np.abs(fit_f[below] / truth_f[below] - 1).max() < 0.01
    assert np.abs(fit_f[~below] / prior_f[~below] - 1).max() < 0.01  # close to the prior, not to the truth
    assert np.abs(truth_f[~below] / prior_f[~below] - 1).max() > 0.03
    rows = mode_rows(result)
    assert [r.observed for r in rows] == below.tolist() and all(not r.moved_by for r in rows[3:])
