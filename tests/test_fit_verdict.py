"""``stage6dof model fit`` judges its data (docs/running.md §5): stale, saturated and garbage records are
refused naming why; ``--force`` writes the file anyway, marked so."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.harness.cli import main
from stage6dof.plant_model.excitation import design_excitation
from stage6dof.plant_model.identification import make_record
from stage6dof.plant_model.identification.verdict import (
    STALE_LIMIT,
    fit_problems,
    record_problems,
    saturated_fraction,
    stale_fraction,
)
from stage6dof.plant_model.parameters import load_parameters
from tests.identification_data import record, write_record

H = 1e-4


@pytest.fixture(scope="module")
def good():
    """A multisine on every leg and the synthetic stage's measured pose (the shipped file as the truth)."""
    p = load_parameters()
    exc = design_excitation(p, "multisine", duration=0.3)
    return p, exc.volts, record(p, exc.volts, H, seed=1)


def _fit(tmp_path, capsys, volts, pose, *extra):
    path = write_record(tmp_path / "data.csv", H, volts, pose)
    rc = main(["model", "fit", str(path), "--out", str(tmp_path / "x.toml"), "--quiet", *extra])
    return rc, capsys.readouterr().err


def _stale(pose: np.ndarray, rest: int) -> np.ndarray:
    """Every second row after the rest rows repeats the one before (a link with stale periods)."""
    out = pose.copy()
    out[rest + 1 :: 2] = out[rest:-1:2][: out[rest + 1 :: 2].shape[0]]
    return out


def test_a_good_record_passes_the_checks(good):
    p, volts, pose = good
    rec = make_record("good", H, volts, pose, p)
    assert record_problems(rec, p) == []
    assert stale_fraction(rec)[0] == 0 and saturated_fraction(rec, p)[0] == 0


def test_a_stale_record_is_refused_naming_why(good, tmp_path, capsys):
    p, volts, pose = good
    rest = make_record("good", H, volts, pose, p).rest_rows
    stale = _stale(pose, rest)
    n, judged = stale_fraction(make_record("stale", H, volts, stale, p))
    assert n > STALE_LIMIT * judged and n == pytest.approx(judged / 2, abs=2)
    rc, err = _fit(tmp_path, capsys, volts, stale)
    assert rc == 2
    assert "stale:" in err and "repeat the previous pose exactly" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.toml").exists()


def test_a_saturated_record_is_refused_naming_why(good, tmp_path, capsys):
    p, volts, _pose = good
    railed = volts.copy()
    railed[1000:1200, 0] = p.actuator.V_max  # 200 rows (6.7 %) with V_1 on the rail
    rc, err = _fit(tmp_path, capsys, railed, record(p, railed, H, seed=1))
    assert rc == 2
    assert "saturated: 200 of" in err and "V_max = 100 V" in err
    assert not (tmp_path / "x.toml").exists()


def test_fit_problems_name_the_residual_and_the_bounds():
    assert fit_problems(1.05, []) == []
    (why,) = fit_problems(564.0, [])
    assert "564 × the sensor noise" in why
    assert fit_problems(1.0, ["zeta", "zeta"]) == ["zeta ended on a bound of the search"]
    assert len(fit_problems(float("nan"), ["k_t"])) == 2  # NaN is not "within the limit"


@pytest.mark.slow
def test_a_garbage_record_is_refused_and_force_writes_it_marked(good, tmp_path, capsys):
    """A disturbance no model of the stage makes (50 × the noise, after the rest rows): the fit is refused."""
    p, volts, pose = good
    rest = make_record("good", H, volts, pose, p).rest_rows
    t = np.arange(pose.shape[0]) * H
    sigma = np.asarray(p.value_dict()["noise_sigma"])
    garbage = pose + np.where(t[:, None] >= rest * H, 50 * sigma * np.sin(2 * np.pi * 1234.0 * t)[:, None], 0.0)
    rc, err = _fit(tmp_path, capsys, volts, garbage)
    assert rc == 2 and "refused the fit" in err and "× the sensor noise" in err
    assert not (tmp_path / "x.toml").exists()
    assert "the fit was refused" in (tmp_path / "fit-report.md").read_text(encoding="utf-8")
    rc, err = _fit(tmp_path, capsys, volts, garbage, "--force")
    assert rc == 0 and "warning (--force)" in err
    text = (tmp_path / "x.toml").read_text(encoding="utf-8")
    assert "# FORCED (--force) despite: the RMS residual" in text
    forced = load_parameters(tmp_path / "x.toml")
    measured = [n for n, s in forced.sources.items() if s == "measured"]
    assert measured and all(forced.notes[n].startswith("FORCED (--force)") for n in measured)
