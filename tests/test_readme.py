"""The README's path works as written (README.md "Quick start", "Drive the FMUs from fmpy",
"Hardware in the loop in five steps").

- the fmpy example (examples/fmpy_loop.py, shown verbatim in the README: tests/test_docs.py)
  drives the native FMUs and gives the rows of ``stage6dof run`` on the same loop;
- ``fmpy.simulate_fmu`` on each native FMU with no step size runs at the 1e-4 s of its
  ``DefaultExperiment``;
- every shell block of the README but the ``make`` lines runs as written from a checkout
  (``stage6dof`` being this venv's), and each command leaves the files it names;
- the headline table of errors is what ``stage6dof run`` gives for those controllers.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.plant_model.conventions import FMU_NAMES, POSE_AXES
from stage6dof.plant_model.parameters import load_parameters
from tests.loops import cli_run

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
STEPS = 500


def test_fmpy_example_gives_the_rows_of_stage6dof_run(fmu_dir, native_fmu_dir, tmp_path):
    out = tmp_path / "fmpy-loop.csv"
    cmd = [sys.executable, str(ROOT / "examples" / "fmpy_loop.py"), str(native_fmu_dir), str(STEPS * 1e-4), str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    example = np.loadtxt(out, delimiter=",", skiprows=1)
    spec = RunSpec("e5", "dmpc", preview=10, duration_s=STEPS * 1e-4, seed=0, fmu_kind="native")
    result = Master(build_system(spec, load_parameters(), fmu_dir)).run()
    assert result.status == "ok" and example.shape == (STEPS, 1 + len(POSE_AXES))
    rows = result.rows()
    ours = np.column_stack([rows[:STEPS, result.columns.index(f"plant.{a}")] for a in POSE_AXES])
    np.testing.assert_array_equal(example[:, 0], rows[:STEPS, result.columns.index("time")])
    scale = np.abs(ours).max(axis=0)
    assert np.ptp(ours[:, 0]) > 1e-8  # the loop moved
    assert (np.abs(example[:, 1:] - ours) <= 1e-9 * np.maximum(scale, 1e-12)).all()


@pytest.mark.parametrize("name", FMU_NAMES)
def test_simulate_fmu_without_a_step_runs_at_the_default_experiment(name, native_fmu_dir):
    path = native_fmu_dir / f"{name}.fmu"
    experiment = read_model_description(str(path)).defaultExperiment
    assert experiment is not None and float(experiment.stepSize) == 1e-4
    res = simulate_fmu(str(path), stop_time=0.01)
    assert np.allclose(np.diff(res["time"]), 1e-4, rtol=0, atol=1e-12)
    assert res["time"][-1] == pytest.approx(0.01, abs=1e-12)


def _shell_blocks() -> list[str]:
    """The README's shell blocks without ``make`` lines, continuation lines joined."""
    blocks = []
    for block in re.findall(r"```sh\n(.*?)```", README, flags=re.S):
        text = block.replace("\\\n", " ")
        lines = [ln.split("  #")[0].rstrip() for ln in text.splitlines()]
        lines = [ln for ln in lines if ln and not ln.startswith("make ")]
        if lines:
            blocks.append("\n".join(lines))
    return blocks


def _named_outputs(block: str) -> list[str]:
    """The files and folders the block's commands say they write."""
    named = re.findall(r"--(?:out|stats|record) (\S+)", block)
    named += re.findall(r"fmpy_loop\.py \S+ \S+ (\S+)", block)
    return named


@pytest.mark.parametrize("block", _shell_blocks(), ids=lambda b: b.split("\n")[0][:40])
def test_readme_shell_block_runs_as_written(block, fmu_dir, native_fmu_dir, tmp_path):
    for item in ("build", "examples", ".venv"):  # a checkout, seen from its top folder
        if (ROOT / item).exists():
            (tmp_path / item).symlink_to(ROOT / item)
    script = f'stage6dof() {{ "{sys.executable}" -m stage6dof.harness "$@"; }}\nset -e\n{block}\n'
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    proc = subprocess.run(
        ["bash", "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False, env=env
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in _named_outputs(block):
        path = tmp_path / name
        assert path.exists(), f"{name} was not written:\n{proc.stdout}{proc.stderr}"
        metrics = path / "metrics.json"
        if metrics.exists():
            assert json.loads(metrics.read_text())["status"] == "ok", name
        if path.suffix == ".json":
            assert json.loads(path.read_text())["status"] in ("completed", "peer stopped"), name


CONTROLLERS = {  # the README table's columns, as stage6dof run options
    "PID, paper tuning": ["--controller", "pid", "--pid-tuning", "paper"],
    "PI, margins tuning": ["--controller", "pid"],
    "DMPC, paper's form": ["--preview", "0"],
    "DMPC, 10-sample preview": [],
}
TABLE_ROWS = {"E4 Y sine": ("e4", "y"), "E5 circle, x": ("e5", "x"), "E5 circle, y": ("e5", "y")}


def _readme_table() -> dict[str, list[str]]:
    head = next(ln for ln in README.splitlines() if ln.startswith("| | PID, paper tuning"))
    assert [c.strip() for c in head.strip("|").split("|")][1:] == list(CONTROLLERS)
    rows = {}
    for line in README.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in TABLE_ROWS:
            rows[cells[0]] = cells[1:]
    return rows


def test_readme_error_table_is_what_the_runs_give(fmu_dir, native_fmu_dir, tmp_path):
    """The README's headline table (seed 0, native FMUs, measured / true max error in % of range)."""
    table = _readme_table()
    assert set(table) == set(TABLE_ROWS)
    for col, (label, options) in enumerate(CONTROLLERS.items()):
        for scenario in ("e4", "e5"):
            axes = cli_run(scenario, tmp_path / f"{scenario}-{col}", fmu_dir, *options)["axes"]
            for row, (sc, axis) in TABLE_ROWS.items():
                if sc == scenario:
                    e = axes[axis]
                    got = f"{e['max_error_pct']:.2f} / {e['max_error_true_pct']:.2f}"
                    assert table[row][col] == got, (row, label, got)
