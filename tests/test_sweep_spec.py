"""Sweep files: validation before anything runs, draws, run ids (no co-simulation here)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.sweep.draws import draw_rng, parse_distribution
from stage6dof.harness.sweep.spec import SweepError, load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parent.parent

BASE = """
[sweep]
scenario = "e5"
duration_s = 0.4
window_start_s = 0.2

[[controllers]]
type = "dmpc"
preview = 0
"""


def _parse(text: str, fmu_dir: Path, tmp_path: Path):
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return load_sweep(path, fmu_dir=fmu_dir)


MALFORMED = [
    # (extra TOML, the message must contain)
    ('[monte_carlo]\nsamples = 2\nplant.k_tt = "±10 %"\n', "unknown parameter 'k_tt' (did you mean 'k_t'?)"),
    ("[grid]\nplant.stifness = [1.0]\n", "unknown parameter 'stifness'"),
    (
        '[monte_carlo]\nsamples = 2\nplant.zeta = { dist = "uniform", low = 0.04, high = 0.02 }\n',
        "plant.zeta: low = 0.04 is not below high = 0.02",
    ),
    (
        '[monte_carlo]\nsamples = 2\nplant.m_p = { dist = "normal", std = -0.01 }\n',
        "plant.m_p: std = -0.01 must not be negative",
    ),
    (
        '[monte_carlo]\nsamples = 2\nplant.bw_alpha = { dist = "lognormal", sigma = -1.0 }\n',
        "sigma = -1.0 must not be negative",
    ),
    ('[monte_carlo]\nsamples = 2\nseed = { dist = "integers", low = 5, high = 1 }\n', "low = 5 is above high = 1"),
    ('[monte_carlo]\nsamples = 2\nplant.k_t = { dist = "gamma", k = 1 }\n', "dist = 'gamma' is not one of"),
    ('[monte_carlo]\nsamples = 2\nplant.k_t = { dist = "uniform", low = 1.0 }\n', "needs high"),
    # a draw the parameter file rejects: zeta must lie in (0, 1)
    (
        '[monte_carlo]\nsamples = 20\nmaster_seed = 1\nplant.zeta = { dist = "normal", mean = 0.03, std = 0.5 }\n',
        "parameter 'zeta' must lie in (0, 1)",
    ),
    (
        '[monte_carlo]\nsamples = 2\nplant.misalignment_seed = { dist = "uniform", low = 0, high = 9 }\n',
        "parameter 'misalignment_seed' must be an integer",
    ),
    ("[grid]\nplant.zeta = [0.03, 1.5]\n", "[grid] plant.zeta: parameter 'zeta' must lie in (0, 1), got 1.5"),
    ("[plant]\nk_amp = [1.0, 1.0]\n", "parameter 'k_amp' must be a list of 6 numbers"),
    ("[plant]\nV_bias = 120.0\n", "'V_bias' = 120.0 lies outside V_min..V_max"),
    ("[plant]\nr_w = 2.0\n", "'r_w' (section [dmpc]) is not a plant entry"),
    ("[monte_carlo]\nsamples = 3\n", "no distribution to draw from"),
    ('[monte_carlo]\nsamples = -1\nplant.k_t = "±10 %"\n', "samples = -1 must be >= 0"),
    ('[monte_carlo]\nsamples = 2\nplant.k_t = "10 percent"\n', "must read '±X %'"),
]


@pytest.mark.parametrize(("extra", "message"), MALFORMED, ids=[m[1][:40] for m in MALFORMED])
def test_malformed_sweep_files_are_refused_naming_the_entry(extra, message, fmu_dir, tmp_path):
    with pytest.raises(SweepError) as info:
        _parse(BASE + extra, fmu_dir, tmp_path)
    assert message in str(info.value)
    assert str(tmp_path / "s.toml") in str(info.value)  # names the file too


CONTROLLER_ERRORS = [
    ('[[controllers]]\ntype = "dmpc"\nlabel = "b"\ngrid = { r_ww = [1.0] }\n', "no parameter 'r_ww' (did you mean"),
    ('[[controllers]]\ntype = "dmpc"\nlabel = "b"\ngrid = { Np = [20, 500] }\n', "Np = 500 is above its maximum 400"),
    (
        '[[controllers]]\ntype = "dmpc"\nlabel = "b"\ngrid = { Nc = [4, 30] }\nsettings = { Np = 20 }\n',
        "'Nc' = 30 must not exceed 'Np' = 20",
    ),
    ('[[controllers]]\ntype = "dmpc"\nlabel = "b"\nsettings = { r_w = -1.0 }\n', "r_w = -1.0 is below its minimum"),
    ('[[controllers]]\ntype = "dmpc"\nlabel = "b"\nsettings = { Np = 4.5 }\n', "Np = 4.5 must be an integer"),
    ('[[controllers]]\ntype = "pid"\nlabel = "b"\ntuning = "fast"\n', "tuning = 'fast' is not one of"),
    ('[[controllers]]\ntype = "lqr"\n', "type = 'lqr' is not one of dmpc, pid"),
    ('[[controllers]]\ntype = "dmpc"\npreview = 0\n', "label 'dmpc-preview0' is used twice"),
    ('[[controllers]]\ntype = "dmpc"\nlabel = "b"\nsettings = { preview_samples = 3 }\n', "use the controller's"),
    (
        '[[controllers]]\ntype = "dmpc"\nlabel = "b"\nsettings = { parameter_overrides = "m_p = -0.2" }\n',
        "parameter_overrides: parameter 'm_p' must be > 0, got -0.2",
    ),
    (
        '[[controllers]]\ntype = "pid"\nlabel = "b"\nsettings = { parameter_overrides = "k_tt = 1e6" }\n',
        "parameter_overrides: parameter_overrides: unknown parameter 'k_tt'",
    ),
]


@pytest.mark.parametrize(("extra", "message"), CONTROLLER_ERRORS, ids=[m[1][:40] for m in CONTROLLER_ERRORS])
def test_bad_controller_entries_are_refused(extra, message, fmu_dir, tmp_path):
    with pytest.raises(SweepError, match=None) as info:
        _parse(BASE + extra, fmu_dir, tmp_path)
    assert message in str(info.value)


def test_other_file_errors(fmu_dir, tmp_path):
    with pytest.raises(SweepError, match="unknown scenario 'e11'"):
        _parse(BASE.replace('"e5"', '"e11"'), fmu_dir, tmp_path)
    with pytest.raises(SweepError, match="E2.*has no tracking error"):
        _parse(BASE.replace('"e5"', '"e2"'), fmu_dir, tmp_path)
    with pytest.raises(SweepError, match="not valid TOML"):
        _parse(BASE + "[grid\n", fmu_dir, tmp_path)
    with pytest.raises(SweepError, match="unknown key 'controler'"):
        _parse(BASE + "[controler]\n", fmu_dir, tmp_path)
    with pytest.raises(SweepError, match="is the same run as run 0"):
        _parse(BASE + "[grid]\nseed = [3, 3]\n", fmu_dir, tmp_path)
    with pytest.raises(SweepError, match="window_start_s = 0.5 s leaves no error window"):
        _parse(BASE.replace("window_start_s = 0.2", "window_start_s = 0.5"), fmu_dir, tmp_path)


def test_cli_refuses_a_bad_file_with_one_line(fmu_dir, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE + '[monte_carlo]\nsamples = 2\nplant.zeta = { dist = "uniform", low = 0.1, high = 0.0 }\n')
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", "sweep", str(bad), "--out", str(out), "--fmu-dir", str(fmu_dir)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0].startswith("stage6dof sweep: ") and "plant.zeta: low = 0.1 is not below high = 0.0" in lines[0]
    assert not (out / "runs.csv").exists()  # refused before anything ran


def test_run_ids_are_stable_when_the_sweep_is_extended(fmu_dir, tmp_path):
    def doc(samples: int, r_w: list[float]) -> str:
        return BASE.replace("preview = 0\n", f"preview = 0\ngrid = {{ r_w = {r_w} }}\n") + (
            f'[monte_carlo]\nsamples = {samples}\nmaster_seed = 7\nplant.k_t = "±10 %"\n'
            'seed = { dist = "integers", low = 0, high = 1000 }\n'
        )

    small = _parse(doc(3, [1.0, 2.0]), fmu_dir, tmp_path)
    big = _parse(doc(5, [1.0, 2.0, 4.0]), fmu_dir, tmp_path)
    assert len(small.runs) == 6 and len(big.runs) == 15
    by_id = {r.run_id: r for r in big.runs}
    for r in small.runs:
        assert r.run_id in by_id, r
        assert by_id[r.run_id].plant == r.plant and by_id[r.run_id].seed == r.seed
    assert len({r.run_id for r in big.runs}) == 15
    # the same draws whatever else the sweep varies (a new distribution leaves the others alone)
    more = _parse(
        doc(3, [1.0, 2.0]) + 'plant.zeta = { dist = "uniform", low = 0.02, high = 0.04 }\n', fmu_dir, tmp_path
    )
    assert [dict(r.plant)["k_t"] for r in more.runs] == [dict(r.plant)["k_t"] for r in small.runs]
    # writing out a default (the scenario's first period as window, the nominal preview) keeps the ids
    implicit = BASE.replace("duration_s = 0.4\nwindow_start_s = 0.2\n", "duration_s = 1.2\n").replace(
        "preview = 0\n", ""
    )
    explicit = implicit.replace("duration_s = 1.2\n", "duration_s = 1.2\nwindow_start_s = 1.0\n").replace(
        'type = "dmpc"\n', 'type = "dmpc"\npreview = 10\nlabel = "renamed"\n'
    )
    assert implicit != explicit
    ids = [_parse(t, fmu_dir, tmp_path).runs[0].run_id for t in (implicit, explicit)]
    assert ids[0] == ids[1]


def test_distributions_and_relative_forms():
    nominal = 3.0e6
    d = parse_distribution("plant.k_t", "±10 %", nominal)
    values = [d.sample(draw_rng(1, i, "plant.k_t")) for i in range(200)]
    assert 0.9 * nominal <= min(values) and max(values) <= 1.1 * nominal
    assert values == [d.sample(draw_rng(1, i, "plant.k_t")) for i in range(200)]  # (master seed, draw) → value
    n = parse_distribution("plant.m_p", {"dist": "normal", "std": "2 %"}, 0.15)
    xs = np.array([n.sample(draw_rng(0, i, "plant.m_p")) for i in range(2000)])
    assert abs(xs.mean() - 0.15) < 0.001 and abs(xs.std() - 0.003) < 0.0005
    v = parse_distribution("plant.k_amp", "±5 %", (0.75, 0.58, 0.58, 1.0, 1.0, 1.0))
    s = v.sample(draw_rng(0, 0, "plant.k_amp"))
    assert isinstance(s, tuple) and len(s) == 6 and len(set(s)) == 6
    c = parse_distribution("plant.hysteresis", {"dist": "choice", "values": [True, False]}, True)
    assert {c.sample(draw_rng(0, i, "x")) for i in range(50)} == {True, False}
    i = parse_distribution("seed", {"dist": "integers", "low": 3, "high": 4}, None)
    assert {i.sample(draw_rng(0, k, "seed")) for k in range(50)} == {3, 4}


def test_small_example_is_exactly_eight_runs_of_two_seconds(fmu_dir):
    spec = load_sweep(ROOT / "examples" / "sweep-small.toml", fmu_dir=fmu_dir)
    assert len(spec.runs) == 8
    assert {r.duration_s for r in spec.runs} == {2.0} and {r.scenario for r in spec.runs} == {"e5"}
    big = load_sweep(ROOT / "examples" / "sweep-robustness.toml", fmu_dir=fmu_dir)
    assert len(big.runs) >= 100


def test_parse_sweep_from_a_mapping(fmu_dir):
    spec = parse_sweep(
        {
            "sweep": {"scenario": "e4", "duration_s": 0.5, "window_start_s": 0.1},
            "controllers": [{"type": "pid", "tuning": "paper"}],
            "grid": {"seed": [0, 1], "plant": {"hysteresis": [True, False]}},
        },
        fmu_dir=fmu_dir,
    )
    assert len(spec.runs) == 4
    assert {dict(r.plant)["hysteresis"] for r in spec.runs} == {True, False}


def test_controller_design_model_override_is_accepted(fmu_dir, tmp_path):
    extra = '[[controllers]]\ntype = "dmpc"\nlabel = "b"\nsettings = { parameter_overrides = "m_p = 0.2" }\n'
    sweep = _parse(BASE + extra, fmu_dir, tmp_path)
    params = [dict(r.controller_params) for r in sweep.runs if r.controller == "b"]
    assert params and all(p.get("parameter_overrides") == "m_p = 0.2" for p in params)
