"""``stage6dof reproduce`` on a short duration produces the report, its tables and plots (docs/model.md §6).

Every run lasts what its experiment asks (``--duration 0.2``: a tracking run's first
period plus 0.2 s, the others in full), records every step of every output, and the
numbers of summary.json and of the report's tables are the scores of those recordings.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.harness.report import CONTROLLER_TITLES, EXPERIMENTS, run_duration
from stage6dof.harness.scoring import score_csv
from stage6dof.plant_model.conventions import POSE_AXES, POSE_MEAS, VOLTAGES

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


SCORED_S = 0.2
STEP_S = 1e-4


def _summary(report_dir: Path) -> dict:
    return json.loads((report_dir / "summary.json").read_text())


def test_each_run_lasts_what_its_experiment_asks_and_records_every_step(report_dir):
    for key, m in _summary(report_dir).items():
        exp, label = key.split("/")
        ref = scenario_reference(exp)
        duration = run_duration(exp, SCORED_S) or ref.duration_s
        if ref.kind == "tracking":
            assert duration == pytest.approx(min(ref.duration_s, ref.period_s + SCORED_S)), key
        assert m["steps"] == round(duration / STEP_S), key
        ts = report_dir / "runs" / exp / label / "timeseries.csv"
        with ts.open() as f:
            header = f.readline().strip().split(",")
            assert sum(1 for _ in f) == m["steps"] + 1, key  # t = 0 … the duration
        wanted = {"time", *(f"plant.{a}" for a in (*POSE_MEAS, *POSE_AXES))}
        wanted |= {f"controller.{v}" for v in VOLTAGES} if exp != "e2" else set()
        assert wanted <= set(header), (key, sorted(wanted - set(header)))


def test_summary_and_tables_are_the_recorded_runs_scores(report_dir):
    summary = _summary(report_dir)
    sections = re.split(r"^## ", (report_dir / "report.md").read_text(), flags=re.MULTILINE)
    for exp in ("e4", "e5"):
        ref = scenario_reference(exp)
        section = next(s for s in sections if s.startswith(ref.name))
        for label in ("pid-paper", "pi-margins", "dmpc-paper", "dmpc-preview"):
            m = summary[f"{exp}/{label}"]
            ts = report_dir / "runs" / exp / label / "timeseries.csv"
            again = score_csv(scenario_reference(exp), ts, m["window_start_s"])
            for a in POSE_AXES:
                for k, v in m["axes"][a].items():
                    assert again["axes"][a][k] == (None if v is None else pytest.approx(v, rel=1e-12)), (exp, a, k)
            row = next(r for r in section.splitlines() if r.startswith(f"| {CONTROLLER_TITLES[label]} |"))
            cells = [c.strip() for c in row.strip("|").split("|")]
            for i, j in enumerate(ref.moving_axes):
                e = m["axes"][POSE_AXES[j]]
                assert cells[1 + i] == f"{e['max_error_pct']:.2f} / {e['max_error_true_pct']:.2f}", (exp, label)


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
