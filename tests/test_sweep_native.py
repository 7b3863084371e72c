"""Sweeps of the native FMUs: ``[sweep] fmu_kind`` and ``stage6dof sweep --fmu-kind`` reach every run.

The kind is validated with the file (one line naming the entry), the controllers'
parameters are checked against the chosen kind's model descriptions (a native DMPC fixes
Np at generation), the run ids of Python sweeps stay as they were while a native sweep's
differ, and a small sweep through the local pool gives the native rows, which score
within 0.01 points of the Python rows (docs/interfaces.md §6).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from stage6dof.fmus.kinds import FMI2_KINDS
from stage6dof.harness.sweep.driver import run_sweep
from stage6dof.harness.sweep.results import read_parquet
from stage6dof.harness.sweep.spec import SweepError, load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parent.parent

DOC = {
    "sweep": {"name": "kinds", "scenario": "e5", "duration_s": 0.3, "window_start_s": 0.1},
    "controllers": [{"type": "dmpc", "preview": 10}],
    "grid": {"seed": [0, 1]},
}


def _with(**sweep) -> dict:
    return {**DOC, "sweep": {**DOC["sweep"], **sweep}}


def test_fmu_kind_reaches_every_run_and_only_a_native_sweep_changes_the_ids(fmu_dir):
    plain = parse_sweep(DOC, fmu_dir=fmu_dir)
    python = parse_sweep(_with(fmu_kind="python"), fmu_dir=fmu_dir)
    native = parse_sweep(_with(fmu_kind="native"), fmu_dir=fmu_dir)
    assert plain.fmu_kind == "python" and native.fmu_kind == "native"
    assert {r.fmu_kind for r in plain.runs} == {"python"} and {r.fmu_kind for r in native.runs} == {"native"}
    assert [r.run_id for r in python.runs] == [r.run_id for r in plain.runs]
    assert not {r.run_id for r in native.runs} & {r.run_id for r in plain.runs}
    # the option beats the file, both ways
    assert parse_sweep(_with(fmu_kind="native"), fmu_dir=fmu_dir, fmu_kind="python").fmu_kind == "python"
    assert {r.fmu_kind for r in parse_sweep(DOC, fmu_dir=fmu_dir, fmu_kind="native").runs} == {"native"}


def test_a_bad_fmu_kind_is_refused_naming_the_entry(fmu_dir):
    with pytest.raises(SweepError, match=r"<sweep>: \[sweep\] fmu_kind = 'c' is not one of python, native"):
        parse_sweep(_with(fmu_kind="c"), fmu_dir=fmu_dir)


def test_controller_settings_are_checked_against_the_chosen_kind(fmu_dir):
    """Np is a run-time parameter of the Python DMPC, fixed at generation in the native one."""
    doc = {**DOC, "controllers": [{"type": "dmpc", "preview": 0, "grid": {"Np": [30, 40]}}]}
    assert len(parse_sweep(doc, fmu_dir=fmu_dir).runs) == 4
    with pytest.raises(SweepError, match=r"\[\[controllers\]\] #1 grid Np = 30: this FMU fixes Np at 40"):
        parse_sweep(doc, fmu_dir=fmu_dir, fmu_kind="native")


@pytest.fixture(scope="module")
def tables(fmu_dir, native_fmu_dir, tmp_path_factory) -> dict[str, list[dict]]:
    """The same three runs (three seeds) with each kind, two local workers."""
    tmp = tmp_path_factory.mktemp("sweep_kinds")
    doc = {**DOC, "grid": {"seed": [0, 1, 2]}}
    out = {}
    for kind in FMI2_KINDS:
        spec = parse_sweep(doc, fmu_dir=fmu_dir, fmu_kind=kind)
        summary = run_sweep(spec, tmp / kind, engine="local", workers=2, progress=False, report=False)
        out[kind] = sorted(read_parquet(summary.parquet), key=lambda r: r["seed"])
    return out


def test_native_sweep_rows_score_like_the_python_rows(tables):
    py, nat = tables["python"], tables["native"]
    assert len(py) == len(nat) == 3
    assert all(r["status"] == "ok" for r in py + nat), [r["error"] for r in py + nat]
    worst = 0.0
    for a, b in zip(py, nat, strict=True):
        assert a["seed"] == b["seed"]
        for axis in ("x", "y"):
            for key in ("max_error_pct", "max_error_true_pct"):
                d = abs(a[f"{key}_{axis}"] - b[f"{key}_{axis}"])
                worst = max(worst, d)
                assert d <= 0.01, (axis, key, a[f"{key}_{axis}"], b[f"{key}_{axis}"])
    # the runs differ from one another (the noise seeds): the comparison is not of one number
    assert len({r["max_error_true_pct_x"] for r in py}) == 3
    # and the native rows are the native FMUs' own: the true-pose scores differ in their last digits
    # (the measured ones are quantised to 16 bits and may agree exactly)
    assert any(a["rms_error_true_x"] != b["rms_error_true_x"] for a, b in zip(py, nat, strict=True))
    print(f"largest difference of a max-error metric, native vs python: {worst:.3g} points")


def test_cli_fmu_kind_option(native_fmu_dir, tmp_path):
    """An FMU folder holding only the native FMUs: the file's python kind is refused, --fmu-kind native runs."""
    only_native = tmp_path / "fmus" / "native"
    only_native.mkdir(parents=True)
    for fmu in native_fmu_dir.glob("*.fmu"):
        shutil.copy(fmu, only_native / fmu.name)
    sweep = tmp_path / "one.toml"
    sweep.write_text(
        '[sweep]\nscenario = "e5"\nduration_s = 0.2\nwindow_start_s = 0.1\nfmu_kind = "python"\n'
        '[[controllers]]\ntype = "pid"\n',
        encoding="utf-8",
    )
    cmd = [sys.executable, "-m", "stage6dof.harness", "sweep", str(sweep), "--fmu-dir", str(tmp_path / "fmus")]
    cmd += ["--quiet", "--no-report", "--workers", "1", "--out", str(tmp_path / "out")]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False, timeout=300)
    assert proc.returncode == 2 and "PID.fmu does not exist" in proc.stderr, proc.stderr
    proc = subprocess.run([*cmd, "--fmu-kind", "native"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = read_parquet(tmp_path / "out" / "runs.parquet")
    assert len(rows) == 1 and rows[0]["status"] == "ok", rows
    assert rows[0]["run_id"] == load_sweep(sweep, fmu_dir=tmp_path / "fmus", fmu_kind="native").runs[0].run_id
