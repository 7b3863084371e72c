"""Sweeps that run: local vs Dask, a failing run, SIGKILL and resume (short E5 runs).

Every run is a full co-simulation through the FMUs; the runs here are 0.3-0.4 s of E5
with the error window from 0.2 s, so the whole file takes well under a minute or two
on 2 shared cores.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stage6dof.harness.sweep.driver import run_sweep
from stage6dof.harness.sweep.results import TIMING_COLUMNS, read_parquet
from stage6dof.harness.sweep.spec import load_sweep

ROOT = Path(__file__).resolve().parent.parent

# 4 runs: r_w × m_p; m_p = 1e-300 kg passes validation (> 0) but makes the plant's
# discretisation overflow, so that run fails at initialisation: the plant refuses it, named.
MIXED = """
[sweep]
name = "mixed"
scenario = "e5"
duration_s = 0.3
window_start_s = 0.2

[[controllers]]
label = "dmpc"
type = "dmpc"
preview = 0
grid = { r_w = [1.0, 2.0] }

[grid]
plant.m_p = [0.15, 1e-300]

[monte_carlo]
samples = 1
master_seed = 11
plant.k_t = "±5 %"
seed = { dist = "integers", low = 0, high = 1000 }
"""

RESUME = """
[sweep]
name = "resume"
scenario = "e5"
duration_s = 0.4
window_start_s = 0.2

[[controllers]]
type = "dmpc"
preview = 0

[monte_carlo]
samples = 7
master_seed = 3
plant.zeta = { dist = "uniform", low = 0.02, high = 0.04 }
seed = { dist = "integers", low = 0, high = 99 }
"""


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def mixed_spec(fmu_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("mixed") / "mixed.toml"
    path.write_text(MIXED, encoding="utf-8")
    return load_sweep(path, fmu_dir=fmu_dir)


def test_local_and_dask_give_identical_tables_and_a_failing_run_is_a_row(mixed_spec, tmp_path):
    local = run_sweep(mixed_spec, tmp_path / "local", engine="local", workers=2, progress=False)
    assert not local.interrupted and local.ran == 4
    dask = run_sweep(mixed_spec, tmp_path / "dask", engine="dask", workers=2, progress=False)
    assert not dask.interrupted and dask.ran == 4
    a, b = read_parquet(local.parquet), read_parquet(dask.parquet)
    assert [r["run_id"] for r in a] == [r.run_id for r in mixed_spec.runs]
    assert _strip(a) == _strip(b)  # same seeds → the same numbers in every column but wall time
    failed = [r for r in a if r["status"] != "ok"]
    ok = [r for r in a if r["status"] == "ok"]
    assert len(failed) == 2 and len(ok) == 2
    for r in failed:
        assert r["plant.m_p"] == 1e-300 and r["steps"] == 0
        assert "'plant'" in r["error"] and "the discretised plant is not finite" in r["error"], r["error"]
        assert "m_p = 1e-300" in r["error"] and r["max_error_pct_x"] is None
    for r in ok:
        assert r["error"] is None and r["steps"] == 3000 and r["sim_time_s"] == pytest.approx(0.3)
        assert 0 < r["max_error_pct_x"] < 5 and 0 < r["rms_error_true_y"] < r["max_error_true_y"]
        assert r["max_error_pct_alpha"] is None  # the circle does not move alpha
        assert r["wall_s"] > r["sim_wall_s"] > 0
    assert ok[0]["ctrl.r_w"] != ok[1]["ctrl.r_w"] and ok[0]["max_error_x"] != ok[1]["max_error_x"]
    report = (tmp_path / "local" / "report.md").read_text()
    assert "## Failed runs" in report and "the discretised plant is not finite" in report and "Worst cases" in report
    assert (tmp_path / "local" / "max_error_e5.png").stat().st_size > 1000
    # a second call skips every finished row (failed ones too, unless asked)
    again = run_sweep(mixed_spec, tmp_path / "local", engine="local", workers=1, progress=False, report=False)
    assert again.ran == 0 and again.skipped == 4


def _data_rows(csv: Path) -> int:
    if not csv.exists():
        return 0
    return max(0, csv.read_text(encoding="utf-8").count("\n") - 1)


def test_sigkill_and_resume_gives_every_run_once_and_the_same_numbers(fmu_dir, tmp_path):
    sweep = tmp_path / "resume.toml"
    sweep.write_text(RESUME, encoding="utf-8")
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "stage6dof.harness",
        "sweep",
        str(sweep),
        "--out",
        str(out),
        "--workers",
        "1",
        "--fmu-dir",
        str(fmu_dir),
        "--fmu-kind",
        "python",  # the reference below runs the file's kind, python (the command's default is native)
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 150
        while _data_rows(out / "runs.csv") < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no rows within 150 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the test started this group; its workers die with the parent
        except ProcessLookupError:
            pass
    first = _data_rows(out / "runs.csv")
    assert 2 <= first < 7, first
    done = subprocess.run(
        cmd[:-1] + ["--workers", "2", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert f"{first} already done" in done.stdout
    lines = (out / "runs.csv").read_text(encoding="utf-8").splitlines()[1:]
    ids = [line.split(",", 1)[0] for line in lines]
    spec = load_sweep(sweep, fmu_dir=fmu_dir)
    assert sorted(ids) == sorted(r.run_id for r in spec.runs)  # every run exactly once
    reference = run_sweep(spec, tmp_path / "reference", engine="local", workers=2, progress=False, report=False)
    resumed = read_parquet(out / "runs.parquet")
    assert all(r["status"] == "ok" for r in resumed)
    assert _strip(resumed) == _strip(read_parquet(reference.parquet))
