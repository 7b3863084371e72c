"""Our master runs FMI 3.0 systems, and systems mixing FMI 2.0 and 3.0 FMUs (docs/interfaces.md §5).

An FMI 3.0 array element connects to the FMI 2.0 scalar of the same axis (``pose_meas[0]``
↔ ``x_meas``): the closed loop of the FMI 3.0 FMUs through our master equals the native
FMI 2.0 loop bit for bit (noise on, same seed: the same algorithm and compiler), and so
does a mixed loop (FMI 3.0 plant, FMI 2.0 DMPC); the recorded columns keep the scalar
names; ``stage6dof run --fmu-kind fmi3`` runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.harness.system import Component, check_system

ROOT = Path(__file__).resolve().parents[1]
DURATION = 0.2


def _run(desc) -> tuple[list[str], np.ndarray]:
    result = Master(desc).run()
    assert result.status == "ok", result.error
    return result.columns, result.rows()


def _swap(desc, component: str, folder: Path):
    comps = tuple(
        Component(c.name, folder / Path(c.fmu).name, c.parameters) if c.name == component else c
        for c in desc.components
    )
    return desc.__class__(**{**desc.__dict__, "components": comps})


@pytest.fixture(scope="module")
def loops(fmu_dir, native_fmu_dirs):
    native = build_system(RunSpec("e5", "dmpc", duration_s=DURATION, seed=4, fmu_kind="native"), fmu_dir=fmu_dir)
    fmi3 = build_system(RunSpec("e5", "dmpc", duration_s=DURATION, seed=4, fmu_kind="fmi3"), fmu_dir=fmu_dir)
    mixed = _swap(native, "plant", native_fmu_dirs["fmi3"])
    return {"native": native, "fmi3": fmi3, "mixed": mixed}


def test_the_checked_fmi3_plant_has_the_fmi2_scalar_names(loops):
    checked = check_system(loops["fmi3"])
    plant = checked.variables["plant"]
    for name in ("V_1", "V_6", "x_meas", "z_meas", "x", "theta_y", "delta_1", "delta_6", "seed"):
        assert name in plant, name
    assert {c.name for c in loops["fmi3"].components} == {"plant", "controller", "trajectory"}
    assert checked.models["plant"].fmiVersion == "3.0"


@pytest.mark.parametrize("kind", ["fmi3", "mixed"])
def test_the_loop_equals_the_native_fmi2_loop_bit_for_bit(loops, kind):
    cols, rows = _run(loops["native"])
    cols3, rows3 = _run(loops[kind])
    assert cols3 == cols  # the scalar names, in the same order
    assert rows3.shape == rows.shape and rows.shape[0] == round(DURATION / 1e-4) + 1
    assert np.array_equal(rows3, rows), np.max(np.abs(rows3 - rows))
    assert np.ptp(rows[:, cols.index("controller.V_2")]) > 1.0  # the loop moved the stage


def test_cli_runs_the_fmi3_kind(fmu_dir, native_fmu_dirs, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "stage6dof.harness",
            "run",
            "e5",
            "--duration",
            "1.2",
            "--fmu-kind",
            "fmi3",
            "--fmu-dir",
            str(fmu_dir),
            "--out",
            str(out),
            "--quiet",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and 0 < metrics["axes"]["x"]["max_error_pct"] < 1.0
    assert all(g for g in metrics["provenance"]["fmu_guids"].values())


def test_set_generates_the_same_dmpc_for_fmi3(loops, tmp_path):
    """``--kind fmi3 --set Np=30 Nc=3``: the FMI 3.0 DMPC fixes them as the native FMI 2.0 one
    generated with the same --set, and the loop with either is the same bit for bit."""
    from stage6dof.fmus import native
    from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE

    generation = native.parse_settings(["Np=30", "Nc=3"])
    two = native.build_native_fmu("DMPC", tmp_path / "fmi2", DEFAULT_PARAMETER_FILE, generation)
    three = native.build_fmi3_fmu("DMPC", tmp_path / "fmi3", DEFAULT_PARAMETER_FILE, generation)
    cols, rows = _run(_swap(loops["native"], "controller", two.parent))
    cols3, rows3 = _run(_swap(loops["native"], "controller", three.parent))
    _, nominal = _run(loops["native"])
    assert cols3 == cols and np.array_equal(rows3, rows), np.max(np.abs(rows3 - rows))
    assert not np.array_equal(rows, nominal)  # Np = 30, Nc = 3 is another controller
    md = check_system(_swap(loops["native"], "controller", three.parent)).variables["controller"]
    assert md["Np"].start in ("30", 30)
