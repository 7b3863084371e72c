"""Excitation sequences (plant_model.excitation, stage6dof model excite): bias to bias, in range and slew."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.harness.cli import main
from stage6dof.plant_model.excitation import SLEW_MARGIN, ExcitationError, design_excitation, load_excitation_csv
from stage6dof.plant_model.parameters import load_parameters

P = load_parameters()
V = P.value_dict()
SLEW = np.array([V["slew_rate_in"]] * 3 + [V["slew_rate_out"]] * 3)


def _check_frame(exc, h: float, legs) -> None:
    v = exc.volts
    assert np.all(v[0] == V["V_bias"]) and np.all(v[-1] == V["V_bias"])
    assert np.all(v[:10] == V["V_bias"]) and np.all(v[-10:] == V["V_bias"])  # at rest before and after
    assert v.min() >= V["V_min"] and v.max() <= V["V_max"]
    rate = np.abs(np.diff(v, axis=0)).max(axis=0)
    assert np.all(rate <= SLEW_MARGIN * SLEW * h * (1 + 1e-12))
    for leg in range(1, 7):
        ptp = np.ptp(v[:, leg - 1])
        assert (ptp > 1.0) if leg in legs else (ptp == 0.0), (leg, ptp)
    assert exc.sample_time == h and exc.legs == tuple(sorted(legs))


@pytest.mark.parametrize("kind", ["steps", "chirp", "prbs", "multisine"])
@pytest.mark.parametrize(("h", "legs"), [(1e-4, (1, 2, 3, 4, 5, 6)), (2.5e-4, (2, 6))])
def test_sequences_start_and_end_at_the_bias_inside_range_and_slew(kind, h, legs):
    exc = design_excitation(P, kind, legs=legs, duration=1.2, sample_time=h)
    _check_frame(exc, h, legs)


def test_steps_reach_every_level_one_leg_at_a_time():
    exc = design_excitation(P, "steps", amplitude=30.0, duration=3.0)
    dev = exc.volts - V["V_bias"]
    assert np.all(np.count_nonzero(dev, axis=1) <= 1)  # one leg at a time
    for leg in range(6):
        assert dev[:, leg].max() == pytest.approx(30.0) and dev[:, leg].min() == pytest.approx(-30.0)
        assert np.any(np.isclose(dev[:, leg], 15.0)) and np.any(np.isclose(dev[:, leg], -7.5))


def test_multisine_legs_share_no_frequency_and_prbs_legs_are_uncorrelated():
    ms = design_excitation(P, "multisine", duration=1.0, period_s=0.2)
    per = round(0.2 / 1e-4)
    lead = np.flatnonzero(np.any(ms.volts != V["V_bias"], axis=1))[0]
    steady = ms.volts[lead + per : lead + 3 * per] - V["V_bias"]  # two whole periods after the taper
    power = np.abs(np.fft.rfft(steady, axis=0)) ** 2
    lines = power.max(axis=1) > 1e-6 * power.max()
    share = power[lines].max(axis=1) / power[lines].sum(axis=1)
    assert lines.sum() > 100 and share.min() > 0.999  # every line belongs to one leg
    pr = design_excitation(P, "prbs", duration=2.0, seed=3)
    corr = np.corrcoef((pr.volts - V["V_bias"]).T)
    assert np.abs(corr[~np.eye(6, dtype=bool)]).max() < 0.1


def test_an_excitation_beyond_the_sensor_range_is_refused():
    with pytest.raises(ExcitationError, match=r"beyond 90% of the sensors' range .*lower --amplitude"):
        design_excitation(P, "prbs", amplitude=45.0, duration=1.0)
    with pytest.raises(ExcitationError, match=r"--amplitude 60.0 V must lie in \(0, 50\] V"):
        design_excitation(P, "steps", amplitude=60.0)


def test_the_command_writes_a_file_that_reads_back(tmp_path, capsys):
    out = tmp_path / "excite.csv"
    assert main(["model", "excite", "--kind", "chirp", "--legs", "1,4", "--duration", "0.5", "--out", str(out)]) == 0
    assert "legs 1,4" in capsys.readouterr().out
    back = load_excitation_csv(out, P)
    again = design_excitation(P, "chirp", legs=(1, 4), duration=0.5)
    assert back.sample_time == pytest.approx(1e-4, rel=1e-12)
    assert np.array_equal(back.volts, again.volts) and back.legs == (1, 4)
    assert main(["model", "excite", "--kind", "chirp", "--legs", "1,9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("stage6dof model: --legs 1,9") and len(err.strip().splitlines()) == 1


def test_the_model_and_hil_play_help_load_no_numerical_library():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from stage6dof.harness.cli import main\n"
        "for argv in (['model', '--help'], ['model', 'fit', '--help'], ['model', 'excite', '--help'],\n"
        "             ['model', 'linearise', '--help'], ['hil', 'play', '--help']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "import stage6dof.plant_model as pm\n"
        "assert callable(pm.linear_model)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'scipy', 'control', 'matplotlib')))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
