"""``stage6dof reproduce`` on a short duration produces the report, its tables and plots (MODEL.md §6)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.harness.report import CONTROLLER_TITLES, EXPERIMENTS
from stage6dof.plant_model.conventions import POSE_AXES

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def report_dir(fmu_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "stage6dof.harness",
            "reproduce",
            "--out",
            str(out),
            "--duration",
            "0.2",
            "--fmu-dir",
            str(fmu_dir),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_report_files_exist(report_dir):
    comparisons = [f"compare_{e}.png" for e in EXPERIMENTS if e not in ("e1", "e2", "e3")]
    for name in ("report.md", "report.html", "summary.json", "bode_legs.png", *comparisons):
        assert (report_dir / name).stat().st_size > 0, name
    html = (report_dir / "report.html").read_text()
    assert html.startswith("<!doctype html>") and "<table>" in html


def test_every_run_ok_and_scored(report_dir):
    summary = json.loads((report_dir / "summary.json").read_text())
    assert len(summary) == 1 + 4 * (len(EXPERIMENTS) - 1)  # E2 open loop, the others × 4 controllers
    for key, m in summary.items():
        assert m["status"] == "ok", (key, m.get("error"))
        exp = key.split("/")[0]
        ref = scenario_reference(exp)
        if ref.kind in ("tracking", "segments"):
            for j in ref.moving_axes:
                e = m["axes"][POSE_AXES[j]]
                for field in ("max_error", "rms_error", "max_error_pct", "max_error_true", "max_error_true_pct"):
                    assert isinstance(e[field], float), (key, POSE_AXES[j], field)
        if exp == "e1":
            assert all(isinstance(v, float) for v in m["settling_time_s"].values()), (key, m["settling_time_s"])
        if exp == "e2":
            assert all(isinstance(v["reached"], float) for v in m["strokes"].values())
        if exp == "e3":
            assert all(v["total"] == 5 for v in m["steps_distinguishable"].values())
        run_dir = report_dir / "runs" / exp / key.split("/")[1]
        assert (run_dir / "metrics.json").exists() and (run_dir / "timeseries.csv").exists()
        assert (run_dir / "response.png").stat().st_size > 0


def test_report_table_has_a_row_per_experiment_and_controller(report_dir):
    md = (report_dir / "report.md").read_text()
    sections = re.split(r"^## ", md, flags=re.MULTILINE)
    for exp in EXPERIMENTS:
        title = scenario_reference(exp).name
        sec = next(s for s in sections if s.startswith(title))
        rows = [
            line
            for line in sec.splitlines()
            if line.startswith("| ") and not line.startswith("| controller") and not line.startswith("| axis")
        ]
        if exp == "e2":
            assert len(rows) == 6
        else:
            for c in ("pid-paper", "pi-margins", "dmpc-paper", "dmpc-preview"):
                assert any(r.startswith(f"| {CONTROLLER_TITLES[c]} |") for r in rows), (exp, c)
        for r in rows:
            for cell in r.strip("|").split("|")[1:]:
                for token in re.findall(r"[-\d.]+|—", cell):
                    if token != "—":
                        float(token)
        if exp not in ("e1", "e2", "e3"):
            for r in rows:
                assert "error" not in r
                measured = r.split("|")[2]
                assert "—" not in measured.split("/")[0], (exp, r)
