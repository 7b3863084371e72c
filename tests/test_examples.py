"""The files in examples/ do what the README says they do (a shortened run each).

- ``closed-loop.toml``: the system file runs the library loop it describes — E5, the
  DMPC with preview 10 on the nominal design, the plant with ``k_t = 3.2e6`` — equal to
  the direct loop to 1e-12 (docs/interfaces.md §1).
- ``reference-square.csv``: ``stage6dof run reference`` scores the square on x and y only,
  over its whole length (a CSV reference has no period), and the scores are those of the
  recorded time series.
- the sweep files expand into the runs their tables ask for; the tracking sweep reproduces the
  shipped move weight.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.reference_csv import load_reference_csv
from stage6dof.controller.settings import DMPCSettings
from stage6dof.harness.master import Master
from stage6dof.harness.scoring import score_csv
from stage6dof.harness.sweep.spec import load_sweep
from stage6dof.harness.system_io import load_system
from stage6dof.plant_model.conventions import POSE_AXES, POSE_MEAS, POSE_REF, VOLTAGES
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.loops import rel_err, split_rows

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
STEPS = 200


def test_closed_loop_system_file_is_the_loop_it_describes(fmu_dir):
    desc = load_system(EXAMPLES / "closed-loop.toml")
    desc = dataclasses.replace(
        desc,
        components=tuple(dataclasses.replace(c, fmu=fmu_dir / Path(c.fmu).name) for c in desc.components),
        stop_s=STEPS * 1e-4,
    )
    result = Master(desc).run()
    assert result.status == "ok" and result.steps == STEPS
    cosim = split_rows(result)
    p = load_parameters()
    dmpc = DMPC(p, DMPCSettings.from_parameters(p, preview_samples=10, r_w=1.0))
    ref = scenario_reference(5, p)

    def direct(plant_params):
        return simulate(StagePlant(plant_params, seed=0), dmpc, ref, STEPS * 1e-4, 1e-4, lead_samples=10, seed=0)

    softer, nominal = direct(p.with_values(k_t=3.2e6)), direct(p)
    assert cosim["t"].size == STEPS + 1
    assert rel_err(cosim["pose_true"][:STEPS], softer.pose_true) <= 1e-12
    assert rel_err(cosim["volts"][1:], softer.volts) <= 1e-12
    assert rel_err(softer.pose_true, nominal.pose_true) > 1e-9  # the file's k_t override reached the plant


@pytest.fixture(scope="module")
def square_run(fmu_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("square")
    args = ["run", "reference", "--reference", str(EXAMPLES / "reference-square.csv"), "--duration", "0.4"]
    args += ["--out", str(out), "--quiet", "--fmu-dir", str(fmu_dir)]
    proc = subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", *args], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return out


def test_csv_reference_example_scores_x_and_y_over_the_whole_run(square_run):
    m = json.loads((square_run / "metrics.json").read_text())
    assert m["status"] == "ok" and m["steps"] == 4000 and m["window_start_s"] == 0.0
    assert m["reference"] == "CSV reference-square.csv" and m["reason"] is None
    # over 0 … 0.4 s the square goes from home to (1, 1) µm at 0.35 s, then y heads for −1 µm
    assert m["axes"]["x"]["range"] == pytest.approx(1e-6, rel=1e-9)
    assert m["axes"]["y"]["range"] == pytest.approx(1e-6, rel=1e-9)
    for a in POSE_AXES:
        e = m["axes"][a]
        moving = a in ("x", "y")
        assert (e["max_error_pct"] is not None) == moving, a
        assert e["max_error"] >= e["rms_error"] > 0 and math.isfinite(e["max_error_true"]), a
        if moving:
            assert e["max_error_pct"] == pytest.approx(100 * e["max_error"] / e["range"], rel=1e-12)


def test_csv_reference_example_records_every_step_and_its_scores_are_the_files(square_run):
    ts = square_run / "timeseries.csv"
    with ts.open() as f:
        header = f.readline().strip().split(",")
        rows = sum(1 for _ in f)
    assert rows == 4001  # t = 0 … 0.4 s
    assert header[0] == "time"
    wanted = [f"plant.{a}" for a in (*POSE_MEAS, *POSE_AXES)] + [f"controller.{v}" for v in VOLTAGES]
    wanted += [f"trajectory.{r}" for r in POSE_REF]
    assert set(wanted) <= set(header)
    m = json.loads((square_run / "metrics.json").read_text())
    again = score_csv(load_reference_csv(EXAMPLES / "reference-square.csv"), ts, None)
    for a in POSE_AXES:
        for key, value in m["axes"][a].items():
            assert again["axes"][a][key] == (None if value is None else pytest.approx(value, rel=1e-12)), (a, key)


def _draws(spec) -> set[tuple]:
    return {run.plant for run in spec.runs}


def test_sweep_examples_expand_into_the_runs_they_describe(fmu_dir):
    small = load_sweep(EXAMPLES / "sweep-small.toml", fmu_dir=fmu_dir)
    assert len(small.runs) == 8  # 4 Monte Carlo plants × 2 controllers
    assert [c.label for c in small.controllers] == ["dmpc-preview", "pi-margins"]
    assert small.plant_columns == ("k_t", "m_p", "zeta", "bw_alpha")
    for label in ("dmpc-preview", "pi-margins"):  # the same four plants for both controllers
        assert {r.plant for r in small.runs if r.controller == label} == _draws(small) and len(_draws(small)) == 4
    nominal = load_parameters()
    for run in small.runs:
        plant = dict(run.plant)
        assert abs(plant["k_t"] / nominal.stiffness.k_t - 1) <= 0.10 and 0.015 <= plant["zeta"] <= 0.045
    robust = load_sweep(EXAMPLES / "sweep-robustness.toml", fmu_dir=fmu_dir)
    assert len(robust.runs) == 2 * 100 * 4  # scenarios × samples × controllers
    assert {r.scenario for r in robust.runs} == {"e5", "e4"} and len(_draws(robust)) == 100
    tuning = load_sweep(EXAMPLES / "sweep-tuning.toml", fmu_dir=fmu_dir)
    assert len(tuning.runs) == 5 * 3 * 3 * 2  # r_w × Np × seeds × k_t
    assert {dict(r.controller_params)["Np"] for r in tuning.runs} == {20, 40, 60}
    assert {dict(r.plant)["k_t"] for r in tuning.runs} == {3.39073e6, 3.7298e6}
    for spec in (small, robust, tuning):
        assert len({r.run_id for r in spec.runs}) == len(spec.runs)  # every run distinct


def test_tracking_sweep_reproduces_the_shipped_move_weight(fmu_dir, native_fmu_dir, tmp_path):
    """examples/sweep-tracking.toml (docs/tracking.md §4): every run bounded under Jacobi coupling, and
    the shipped r_w = 1.0 within 0.05 points of the best move weight on the worst of E4 and E5."""
    from stage6dof.harness.sweep.driver import run_sweep
    from stage6dof.harness.sweep.results import read_parquet

    spec = load_sweep(EXAMPLES / "sweep-tracking.toml", fmu_dir=fmu_dir)
    assert len(spec.runs) == 2 * 4 * 3 and spec.fmu_kind == "native"
    rows = read_parquet(run_sweep(spec, tmp_path, workers=2, progress=False, report=False).parquet)
    assert all(r["status"] == "ok" for r in rows)
    worst: dict[float, float] = {}
    for r in rows:
        axes = ("y",) if r["scenario"] == "e4" else ("x", "y")
        errors = [r[f"max_error{kind}_pct_{a}"] for a in axes for kind in ("", "_true")]
        assert all(math.isfinite(e) and e < 2.0 for e in errors), r["run_id"]
        worst[r["ctrl.r_w"]] = max(worst.get(r["ctrl.r_w"], 0.0), *errors[::2])  # the measured pose
    shipped = load_parameters().value("r_w")
    assert set(worst) == {0.3, 0.6, 1.0, 2.0} and shipped in worst
    assert worst[shipped] <= min(worst.values()) + 0.05, worst
