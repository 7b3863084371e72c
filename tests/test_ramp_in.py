"""References that start away from the stage: the warning, the offsets, the ramp-in.

- The blend (controller.references.ramp_in): home at t = 0, the raw reference bit for
  bit from S on, a quintic smoothstep in between (no jump in position, velocity or
  acceleration at either end).
- The Trajectory FMU's ``ramp_in_s`` outputs exactly the library's blend, read ahead
  by the lead (the blend comes before the lead).
- ``stage6dof run`` on a Lissajous CSV whose y starts at 1.41 µm: one line naming y and
  1.41 µm, the offsets in metrics.json; with ``--ramp-in 0.2`` the y max error after
  0.5 s is below 1 %. A sweep over the CSV reference takes ``ramp_in_s`` too.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.reference_csv import load_reference_csv
from stage6dof.controller.references import ramp_in, smoothstep5
from stage6dof.harness.cli import main
from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.harness.sweep.runner import execute
from stage6dof.harness.sweep.spec import SweepError, parse_sweep
from stage6dof.plant_model.conventions import POSE_REF
from stage6dof.plant_model.parameters import load_parameters

Y0 = 1.41e-6
AMP = 2e-6


@pytest.fixture(scope="module")
def lissajous(tmp_path_factory) -> Path:
    """x = A sin 2πt, y = A sin(4πt + φ) with y(0) = 1.41 µm; rows every 1 ms for 1.5 s."""
    t = np.arange(1501) * 1e-3
    phi = np.arcsin(Y0 / AMP)
    x, y = AMP * np.sin(2 * np.pi * t), AMP * np.sin(4 * np.pi * t + phi)
    path = tmp_path_factory.mktemp("ref") / "lissajous.csv"
    lines = ["time,x,y,alpha,theta_x,theta_y,z"]
    lines += [f"{a!r},{b!r},{c!r},0,0,0,0" for a, b, c in zip(t.tolist(), x.tolist(), y.tolist(), strict=True)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_smoothstep_is_a_quintic_blend_with_flat_ends():
    u = np.linspace(-0.5, 1.5, 2001)
    s = smoothstep5(u)
    assert s[u <= 0].max() == 0.0 and s[u >= 1].min() == 1.0
    assert np.all(np.diff(s) >= 0)  # monotonic
    h = 1e-6
    for end in (0.0, 1.0):
        d1 = (smoothstep5(np.array([end + h])) - smoothstep5(np.array([end - h]))) / (2 * h)
        assert abs(d1[0]) < 1e-9  # no velocity jump
    mid = np.array([0.25, 0.5, 0.75])
    np.testing.assert_allclose(smoothstep5(mid), 10 * mid**3 - 15 * mid**4 + 6 * mid**5, rtol=1e-15)


def test_ramp_in_blends_from_home_into_the_raw_reference(lissajous):
    ref = load_reference_csv(lissajous)
    ramped = ramp_in(ref, 0.2)
    assert ramp_in(ref, 0.0) is ref
    np.testing.assert_array_equal(ramped(0.0), np.zeros(6))
    after = np.arange(2000, 15000) * 1e-4
    np.testing.assert_array_equal(ramped.sample(after), ref.sample(after))  # the raw reference from S on
    t = np.arange(0, 2001) * 1e-4
    r, raw = ramped.sample(t), ref.sample(t)
    np.testing.assert_allclose(r[:, 1], smoothstep5(t / 0.2) * raw[:, 1], rtol=1e-15, atol=1e-22)
    assert np.max(np.abs(np.diff(r[:, 1]))) < 1e-8  # no jump per 0.1 ms step: ≪ the 1.41 µm it starts away


def test_trajectory_fmu_outputs_the_library_blend_led_by_its_lead(fmu_dir, lissajous):
    p = load_parameters()
    spec = RunSpec("reference", "dmpc", preview=10, reference_csv=lissajous, duration_s=0.05, ramp_in_s=0.02)
    system = build_system(spec, p, fmu_dir)
    refs = [f"trajectory.{a}" for a in POSE_REF]
    result = Master(system, record=refs).run()
    assert result.status == "ok"
    rows = result.rows()
    k = np.arange(rows.shape[0])
    expected = ramp_in(load_reference_csv(lissajous, p), 0.02).sample((k + 10) * p.value("sample_time"))
    np.testing.assert_array_equal(rows[:, 1:], expected)
    assert rows[0, 2] != load_reference_csv(lissajous, p)(10 * p.value("sample_time"))[1]  # it is blended


def _run(capsys, out: Path, *args: str) -> tuple[int, dict, str]:
    code = main(["run", "reference", "--quiet", "--out", str(out), *args])
    metrics = json.loads((out / "metrics.json").read_text())
    return code, metrics, capsys.readouterr().err


def test_run_warns_about_the_start_offset_and_ramp_in_removes_it(fmu_dir, lissajous, tmp_path, capsys):
    base = ["--reference", str(lissajous), "--fmu-dir", str(fmu_dir)]
    code, m, err = _run(capsys, tmp_path / "plain", *base, "--duration", "0.3")
    assert code == 0
    lines = [x for x in err.splitlines() if "starts away" in x]
    assert len(lines) == 1 and " y by 1.41 µm" in lines[0] and "--ramp-in" in lines[0] and "--window-start" in lines[0]
    assert " x by" not in lines[0]
    assert m["reference_start_offset"]["y"] == pytest.approx(Y0, rel=1e-12)
    assert m["reference_start_offset"]["x"] == 0.0 and m["reference_start_offset_axes"] == ["y"]
    assert m["axes"]["y"]["max_error_pct"] > 30  # scored from t = 0: the offset, not tracking

    code, m, err = _run(
        capsys, tmp_path / "ramp", *base, "--duration", "1.0", "--ramp-in", "0.2", "--window-start", "0.5"
    )
    assert code == 0 and "starts away" not in err  # the user chose: no note
    assert m["ramp_in_s"] == 0.2 and m["window_start_s"] == 0.5
    assert m["reference_start_offset_axes"] == ["y"]  # still recorded
    assert m["axes"]["y"]["max_error_pct"] < 1.0
    assert m["axes"]["y"]["range"] == pytest.approx(2 * AMP, rel=1e-3)  # against the raw reference


def test_ramp_in_needs_a_tracking_reference(capsys, tmp_path):
    assert main(["run", "e1", "--ramp-in", "0.1", "--out", str(tmp_path / "e1"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ramp-in 0.1" in err[0] and "tracking" in err[0]


def _sweep(lissajous: Path, fmu_dir: Path, ramp: float | None) -> object:
    head = {"scenario": "reference", "reference_csv": str(lissajous), "duration_s": 0.6}
    if ramp is not None:
        head["ramp_in_s"] = ramp
    doc = {"sweep": head, "controllers": [{"type": "dmpc", "preview": 10}], "grid": {"seed": [0, 1]}}
    return parse_sweep(doc, fmu_dir=fmu_dir)


def test_sweep_over_a_csv_reference_takes_the_ramp_in(fmu_dir, lissajous):
    plain, zero, ramped = (_sweep(lissajous, fmu_dir, r) for r in (None, 0.0, 0.1))
    assert [r.run_id for r in zero.runs] == [r.run_id for r in plain.runs]  # old run ids kept
    assert not {r.run_id for r in ramped.runs} & {r.run_id for r in plain.runs}
    assert all(r.ramp_in_s == 0.1 for r in ramped.runs)
    row_plain, row_ramp = execute(plain.runs[0], fmu_dir), execute(ramped.runs[0], fmu_dir)
    assert row_plain["status"] == row_ramp["status"] == "ok"
    assert row_plain["max_error_pct_y"] > 30  # the start offset, scored from 0
    assert row_ramp["max_error_pct_y"] < 5  # blended in, scored from 0.1 s
    with pytest.raises(SweepError, match="ramp_in_s"):
        parse_sweep({"sweep": {"scenario": "e1", "ramp_in_s": 0.1}, "controllers": [{"type": "dmpc"}]}, fmu_dir=fmu_dir)
