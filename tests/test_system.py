"""System descriptions: every malformed one is refused, naming the item (docs/interfaces.md §1)."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from stage6dof.harness.errors import SystemDescriptionError
from stage6dof.harness.system import check_system
from stage6dof.harness.system_io import load_system

ROOT = Path(__file__).resolve().parent.parent

GOOD = """
[system]
step = 1e-4
stop = 0.01
coupling = "gauss-seidel"
{order}
connect_by_name = {by_name}

[components.controller]
fmu = "{fmus}/DMPC.fmu"
parameters = {{ preview_samples = {preview} }}

[components.plant]
fmu = "{fmus}/StagePlant.fmu"
parameters = {{ seed = 3 }}

[components.trajectory]
fmu = "{fmus}/Trajectory.fmu"
parameters = {{ scenario = 5, lead_samples = {lead} }}
{extra}
"""


def write(
    tmp_path: Path,
    fmu_dir: Path,
    order: str = 'order = ["controller", "plant", "trajectory"]',
    by_name: str = "true",
    preview: int = 0,
    lead: int = 0,
    extra: str = "",
    step: str | None = None,
) -> Path:
    text = GOOD.format(order=order, by_name=by_name, fmus=fmu_dir, preview=preview, lead=lead, extra=extra)
    if step is not None:
        text = text.replace("step = 1e-4", f"step = {step}")
    path = tmp_path / "system.toml"
    path.write_text(text, encoding="utf-8")
    return path


def refused(path: Path) -> str:
    with pytest.raises(SystemDescriptionError) as info:
        check_system(load_system(path))
    return str(info.value)


def test_good_system_checks(tmp_path, fmu_dir):
    checked = check_system(load_system(write(tmp_path, fmu_dir)))
    assert checked.order == ["controller", "plant", "trajectory"]
    targets = {f"{tc}.{t.name}" for _sc, _s, tc, t in checked.connections}
    assert {f"plant.V_{i}" for i in range(1, 7)} <= targets
    assert "controller.x_meas" in targets and "controller.z_ref" in targets


def test_unknown_fmu_file(tmp_path, fmu_dir):
    path = write(tmp_path, fmu_dir)
    path.write_text(path.read_text().replace("StagePlant.fmu", "Missing.fmu"))
    msg = refused(path)
    assert "component 'plant'" in msg and "Missing.fmu" in msg and "does not exist" in msg


def test_unknown_variable_in_connection(tmp_path, fmu_dir):
    extra = '[[connections]]\nfrom = "plant.x_measured"\nto = "controller.x_meas"'
    msg = refused(write(tmp_path, fmu_dir, extra=extra))
    assert "'plant' has no variable 'x_measured'" in msg


def test_unknown_parameter(tmp_path, fmu_dir):
    path = write(tmp_path, fmu_dir)
    path.write_text(path.read_text().replace("seed = 3", "sead = 3"))
    assert "unknown parameter 'sead'" in refused(path)


def test_causality_mismatch(tmp_path, fmu_dir):
    extra = '[[connections]]\nfrom = "controller.x_ref"\nto = "plant.V_1"'
    msg = refused(write(tmp_path, fmu_dir, by_name="false", extra=extra))
    assert "controller.x_ref → plant.V_1: source is an input, not an output" in msg


def test_type_mismatch(tmp_path, fmu_dir):
    extra = '[[connections]]\nfrom = "controller.solver_status"\nto = "plant.V_1"'
    msg = refused(write(tmp_path, fmu_dir, by_name="false", extra=extra))
    assert "controller.solver_status → plant.V_1: type Integer does not match Real" in msg


def test_input_connected_twice(tmp_path, fmu_dir):
    extra = (
        '[[connections]]\nfrom = "plant.x_meas"\nto = "controller.y_meas"\n'
        '[[connections]]\nfrom = "plant.y_meas"\nto = "controller.y_meas"'
    )
    msg = refused(write(tmp_path, fmu_dir, by_name="false", extra=extra))
    assert "input controller.y_meas is connected twice" in msg


def test_unconnected_input_without_start(tmp_path, fmu_dir):
    # a foreign FMU: the plant with V_1's start value removed from its model description
    src = fmu_dir / "StagePlant.fmu"
    dst = tmp_path / "NoStart.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                text, n = re.subn(r'(name="V_1"[^>]*>\s*<Real )start="50(?:\.0)?"', r"\1", text)
                assert n == 1
                data = text.encode()
            zout.writestr(item, data)
    path = tmp_path / "open.toml"
    path.write_text(f'[system]\nstop = 0.01\n[components.plant]\nfmu = "{dst}"\n', encoding="utf-8")
    assert "input plant.V_1 is not connected and has no start value" in refused(path)


def test_step_refused_by_controller(tmp_path, fmu_dir):
    msg = refused(write(tmp_path, fmu_dir, step="1e-3"))
    assert "'controller' is designed for sample_time = 0.0001 s and refuses the step 0.001 s" in msg


def test_cycle_without_order(tmp_path, fmu_dir):
    msg = refused(write(tmp_path, fmu_dir, order=""))
    assert "cycle" in msg and "order" in msg


def test_order_must_name_every_component(tmp_path, fmu_dir):
    msg = refused(write(tmp_path, fmu_dir, order='order = ["controller", "plant"]'))
    assert "missing ['trajectory']" in msg


def test_preview_and_lead_must_match(tmp_path, fmu_dir):
    msg = refused(write(tmp_path, fmu_dir, preview=10, lead=5))
    assert "controller.preview_samples = 10 differs from trajectory.lead_samples = 5" in msg


def _wiring(checked) -> list[str]:
    return sorted(f"{sc}.{s.name} → {tc}.{t.name}" for sc, s, tc, t in checked.connections)


def test_jacobi_needs_no_order(tmp_path, fmu_dir):
    gauss_seidel = check_system(load_system(write(tmp_path, fmu_dir)))
    path = write(tmp_path, fmu_dir, order="")
    path.write_text(path.read_text().replace('"gauss-seidel"', '"jacobi"'))
    checked = check_system(load_system(path))
    assert checked.description.coupling == "jacobi"
    assert checked.order == ["controller", "plant", "trajectory"]  # the components as the file lists them
    assert _wiring(checked) == _wiring(gauss_seidel)  # connected by name alike: 6 V, 6 measured, 6 reference
    assert len(_wiring(checked)) == 18 and "trajectory.z_ref → controller.z_ref" in _wiring(checked)


def test_bad_toml_and_bad_coupling(tmp_path, fmu_dir):
    path = tmp_path / "bad.toml"
    path.write_text("[system\nstep = 1")
    with pytest.raises(SystemDescriptionError, match="not valid TOML"):
        load_system(path)
    path = write(tmp_path, fmu_dir)
    path.write_text(path.read_text().replace('"gauss-seidel"', '"newton"'))
    assert "coupling 'newton' is not one of gauss-seidel, jacobi" in refused(path)


CLI_CASES = [  # (how the good file is changed, what stderr must say)
    ({"extra": '[[connections]]\nfrom = "plant.nope"\nto = "controller.x_meas"'}, "'plant' has no variable 'nope'"),
    ({"replace": ("StagePlant.fmu", "Missing.fmu")}, "Missing.fmu' does not exist"),
    (
        {"by_name": "false", "extra": '[[connections]]\nfrom = "controller.x_ref"\nto = "plant.V_1"'},
        "source is an input, not an output",
    ),
    (
        {"by_name": "false", "extra": '[[connections]]\nfrom = "controller.solver_status"\nto = "plant.V_1"'},
        "type Integer does not match Real",
    ),
    (
        {
            "by_name": "false",
            "extra": '[[connections]]\nfrom = "plant.x_meas"\nto = "controller.y_meas"\n'
            '[[connections]]\nfrom = "plant.y_meas"\nto = "controller.y_meas"',
        },
        "is connected twice",
    ),
    ({"step": "1e-3"}, "refuses the step 0.001 s"),
    ({"order": ""}, "cycle"),
    ({"preview": 10, "lead": 5}, "differs from trajectory.lead_samples = 5"),
]


@pytest.mark.parametrize(("change", "message"), CLI_CASES, ids=[m for _c, m in CLI_CASES])
def test_cli_refuses_bad_system_with_one_line(tmp_path, fmu_dir, change, message):
    change = dict(change)
    replace = change.pop("replace", None)
    path = write(tmp_path, fmu_dir, **change)
    if replace:
        path.write_text(path.read_text().replace(*replace))
    proc = subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", "simulate", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode != 0
    assert message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
