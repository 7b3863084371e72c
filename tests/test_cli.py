"""The ``stage6dof`` command line: runs, bad CSV references, help (docs/interfaces.md §6; docs/model.md §6)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEADER = "time,x,y,alpha,theta_x,theta_y,z"


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )


def test_help_on_every_command():
    for cmd in ([], ["build"], ["run"], ["reproduce"], ["simulate"], ["export-ssp"], ["host-env"]):
        proc = cli(*cmd, "--help")
        assert proc.returncode == 0 and "usage:" in proc.stdout, cmd


def test_run_writes_metrics_timeseries_and_plots(fmu_dir, tmp_path):
    out = tmp_path / "run"
    proc = cli(
        "run",
        "e4",
        "--controller",
        "pid",
        "--duration",
        "1.1",
        "--out",
        str(out),
        "--quiet",
        "--fmu-dir",
        str(fmu_dir),
        "--seed",
        "2",
        "--record-every",
        "2",
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["error"] is None and m["steps"] == 11000
    assert m["sim_time_s"] == pytest.approx(1.1) and m["wall_s"] > 0 and m["setup_s"] > 0
    assert m["window_start_s"] == 1.0
    y = m["axes"]["y"]
    assert 0 < y["max_error_pct"] < 5 and y["range"] == pytest.approx(5e-6, rel=1e-3)
    assert m["axes"]["x"]["max_error_pct"] is None  # x does not move in E4
    prov = m["provenance"]
    assert prov["seed"] == 2 and len(prov["parameter_file_sha256"]) == 64
    assert set(prov["fmu_guids"]) == {"controller", "plant", "trajectory"}
    assert prov["versions"]["numpy"] and prov["versions"]["osqp"]
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert rows[0].startswith("time,") and len(rows) == 1 + 5501
    assert (out / "response.png").stat().st_size > 0


def test_run_too_short_for_a_window_gives_null_not_nan(fmu_dir, tmp_path):
    out = tmp_path / "short"
    proc = cli("run", "e5", "--duration", "0.05", "--out", str(out), "--quiet", "--fmu-dir", str(fmu_dir))
    assert proc.returncode == 0, proc.stderr
    text = (out / "metrics.json").read_text()
    assert "NaN" not in text
    m = json.loads(text)
    assert m["axes"]["x"]["max_error"] is None and "no sample in the error window" in m["reason"]


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (["0.0,0,0,0,0,0,0", "0.2,0,0,0,0,0,0", "0.1,0,0,0,0,0,0"], "data row 3 (line 4), column 'time'"),
        (["0.0,0,0,0,0,0,0", "0.0,0,0,0,0,0,0"], "data row 2 (line 3), column 'time'"),
        (["0.0,0,0,0,0,0,0", "0.1,nan,0,0,0,0,0"], "data row 2 (line 3), column 'x'"),
        (["0.0,0,0,0,0,0,0", "0.1,0,9e-6,0,0,0,0"], "data row 2 (line 3), column 'y'"),
        (["0.0,0,0,0,0,0,0", "0.1,0,0,0,0,0,abc"], "data row 2 (line 3), column 'z'"),
    ],
)
def test_bad_csv_is_refused_naming_row_and_column(fmu_dir, tmp_path, rows, message):
    path = tmp_path / "ref.csv"
    path.write_text("\n".join([HEADER, *rows]) + "\n")
    proc = cli(
        "run", "reference", "--reference", str(path), "--out", str(tmp_path / "o"), "--quiet", "--fmu-dir", str(fmu_dir)
    )
    assert proc.returncode != 0
    assert message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_csv_missing_column_is_refused(fmu_dir, tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("time,x,y,alpha,theta_x,z\n0.0,0,0,0,0,0\n")
    proc = cli(
        "run", "reference", "--reference", str(path), "--out", str(tmp_path / "o"), "--quiet", "--fmu-dir", str(fmu_dir)
    )
    assert proc.returncode != 0 and "theta_y" in proc.stderr and "Traceback" not in proc.stderr


def test_good_csv_reference_runs(fmu_dir, tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("\n".join([HEADER, "0.0,0,0,0,0,0,0", "0.1,1e-6,0,0,0,0,0", "0.3,1e-6,0,0,0,0,0"]) + "\n")
    out = tmp_path / "o"
    proc = cli(
        "run",
        "reference",
        "--reference",
        str(path),
        "--out",
        str(out),
        "--quiet",
        "--fmu-dir",
        str(fmu_dir),
        "--duration",
        "0.3",
        "--preview",
        "0",
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["axes"]["x"]["max_error"] < 0.2e-6  # a ramp and a hold, tracked


def test_bad_option_values_are_one_line_errors(fmu_dir, tmp_path):
    proc = cli("run", "e11", "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir))
    assert proc.returncode != 0 and "e11" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli(
        "run", "e5", "--controller", "pid", "--preview", "5", "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir)
    )
    assert proc.returncode != 0 and "--preview 5" in proc.stderr


def test_host_env_names_libpython(tmp_path):
    proc = cli("host-env", "--json")
    env = json.loads(proc.stdout)
    assert Path(env["LD_PRELOAD"]).name.startswith("libpython3") and Path(env["LD_PRELOAD"]).exists()
    assert "site-packages" in env["PYTHONPATH"]
