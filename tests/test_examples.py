"""The files in examples/ run (a shortened run each), as the README shows them."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

from stage6dof.harness.master import Master
from stage6dof.harness.sweep.spec import load_sweep
from stage6dof.harness.system_io import load_system

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def test_closed_loop_system_file_runs(fmu_dir):
    desc = load_system(EXAMPLES / "closed-loop.toml")
    desc = dataclasses.replace(
        desc,
        components=tuple(dataclasses.replace(c, fmu=fmu_dir / Path(c.fmu).name) for c in desc.components),
        stop_s=0.02,
    )
    result = Master(desc).run()
    assert result.status == "ok" and result.steps == 200


def test_csv_reference_example_runs(fmu_dir, tmp_path):
    out = tmp_path / "square"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "stage6dof.harness",
            "run",
            "reference",
            "--reference",
            str(EXAMPLES / "reference-square.csv"),
            "--duration",
            "0.4",
            "--out",
            str(out),
            "--quiet",
            "--fmu-dir",
            str(fmu_dir),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["axes"]["x"]["max_error_pct"] is not None


def test_sweep_examples_parse(fmu_dir):
    for name in ("sweep-small.toml", "sweep-robustness.toml", "sweep-tuning.toml"):
        spec = load_sweep(EXAMPLES / name, fmu_dir=fmu_dir)
        assert spec.runs, name
    assert len(load_sweep(EXAMPLES / "sweep-small.toml", fmu_dir=fmu_dir).runs) == 8
