"""The master against the direct loop of the libraries (docs/interfaces.md §1).

Gauss-Seidel equals the direct loop to 1e-12; Jacobi equals the direct loop's Jacobi
variant (one sample of delay on u); for the DMPC (preview 0 and 10) and the PID. Every
realism effect is on, with the sensor noise seeded.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stage6dof.harness.master import Master
from stage6dof.harness.run import run_scenario
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.plant_model.parameters import load_parameters
from tests.loops import direct_run, master_run, rel_err, split_rows

DURATION = 0.15
CASES = [("dmpc", 0), ("dmpc", 10), ("pid", 0)]


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize(("controller", "preview"), CASES)
def test_master_equals_direct_loop(fmu_dir, controller, preview, coupling):
    direct = direct_run("e5", controller, DURATION, preview=preview, coupling=coupling, seed=4)
    cosim = split_rows(master_run(fmu_dir, "e5", controller, DURATION, preview=preview, coupling=coupling, seed=4))
    n = direct.t.size
    assert cosim["t"].size == n + 1
    np.testing.assert_array_equal(cosim["t"][:n], direct.t)
    assert rel_err(cosim["pose_true"][:n], direct.pose_true) <= 1e-12
    assert rel_err(cosim["pose_measured"][:n], direct.pose_measured) <= 1e-12
    # row k of the master holds the outputs at t_k: the controller's V there is u(k−1)
    if coupling == "gauss-seidel":
        assert rel_err(cosim["volts"][1:], direct.volts) <= 1e-12  # u(k) applied over [t_k, t_k+1)
    else:
        assert rel_err(cosim["volts"][:n], direct.volts) <= 1e-12  # the plant applied u(k−1)
    assert np.ptp(direct.pose_true[:, 0]) > 1e-6  # the loop really moved


def test_gauss_seidel_and_jacobi_differ_by_one_sample_of_delay(fmu_dir):
    gs = split_rows(master_run(fmu_dir, "e5", "dmpc", 0.05, coupling="gauss-seidel"))
    jac = split_rows(master_run(fmu_dir, "e5", "dmpc", 0.05, coupling="jacobi"))
    assert gs["t"].size == jac["t"].size == 501
    np.testing.assert_array_equal(gs["pose_true"][0], np.zeros(6))  # both start at home …
    np.testing.assert_array_equal(jac["pose_true"][0], np.zeros(6))
    np.testing.assert_array_equal(gs["volts"][:2], jac["volts"][:2])  # … and the controller's u(0) is the same
    assert np.abs(gs["volts"][1] - 50.0).max() > 1.0  # E5 starts R away in x: u(0) moves the legs
    # Jacobi: the plant held the controller's initial output (V_bias) over [0, h) and got u(0)
    # one step later, from the same home state: its pose at t_2 is Gauss-Seidel's at t_1, bit for bit.
    np.testing.assert_array_equal(jac["pose_true"][1], np.zeros(6))
    assert np.abs(gs["pose_true"][1]).max() > 1e-8
    np.testing.assert_array_equal(jac["pose_true"][2], gs["pose_true"][1])
    assert rel_err(gs["pose_true"], jac["pose_true"]) > 0.05  # then the two loops part ways


def _extracted_fmus() -> set[str]:
    """Folders in the temp directory that hold an extracted FMU."""
    import tempfile
    from pathlib import Path

    return {str(d) for d in Path(tempfile.gettempdir()).iterdir() if (d / "modelDescription.xml").exists()}


def test_fmu_failure_mid_run_keeps_rows_and_reports(fmu_dir, tmp_path):
    """NaN injected into the plant's input at t = 0.02 s: rows up to then, the FMU named."""
    p = load_parameters()
    spec = RunSpec("e2", "none", duration_s=0.05)
    system = build_system(spec, p, fmu_dir)
    k_fail = 200

    def v1(t: float) -> float:
        return float("nan") if t >= k_fail * p.value("sample_time") - 1e-12 else p.actuator.V_bias + 5.0

    inputs = {f"plant.V_{i}": (lambda t: p.actuator.V_bias) for i in range(2, 7)} | {"plant.V_1": v1}
    csv = tmp_path / "timeseries.csv"
    before = _extracted_fmus()
    result = Master(system, out_path=csv, inputs=inputs).run()
    assert _extracted_fmus() == before  # the FMU's folder is removed, also on error
    assert result.status == "error"
    assert result.failed_component == "plant" and result.failed_call == "fmi2SetReal"
    assert "V_1" in result.error and "nan" in result.error.lower()
    assert result.steps == k_fail
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert rows.shape[0] == k_fail + 1  # t_0 … t_k_fail, every step up to the failure
    assert rows[-1, 0] == pytest.approx(k_fail * p.value("sample_time"))


def test_run_scenario_error_writes_metrics(fmu_dir, tmp_path, monkeypatch):
    """A run that fails mid-way: timeseries.csv up to the failure, metrics.json status error."""
    import stage6dof.harness.scenarios as scenarios_mod  # resolve_run works the inputs out

    p = load_parameters()
    real = scenarios_mod.input_functions

    def failing_inputs(spec, params, reference=None):
        funcs = real(spec, params, reference)
        funcs["plant.V_3"] = lambda t: float("inf") if t >= 0.03 else p.actuator.V_bias
        return funcs

    monkeypatch.setattr(scenarios_mod, "input_functions", failing_inputs)
    out = tmp_path / "run"
    metrics = run_scenario(RunSpec("e2", duration_s=0.1), out, fmu_dir=fmu_dir, plots=False)
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["status"] == metrics["status"] == "error"
    assert "plant" in saved["error"] and "V_3" in saved["error"]
    rows = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert rows[-1, 0] == pytest.approx(0.03)
    assert saved["steps"] == 300


def test_record_every_thins_rows(fmu_dir):
    full = master_run(fmu_dir, "e5", "pid", 0.02)
    thin = master_run(fmu_dir, "e5", "pid", 0.02, record_every=10)
    np.testing.assert_array_equal(thin.rows(), full.rows()[::10])


def test_pooled_instances_rerun_bit_for_bit(fmu_dir):
    """fmi2Reset reuse (sweeps): a second run on the same instances equals a fresh one, bit for bit."""
    from stage6dof.harness.master import InstancePool

    p = load_parameters()
    system = build_system(RunSpec("e5", "dmpc", preview=10, duration_s=0.05, seed=3), p, fmu_dir)
    fresh = Master(system).run().rows()
    pool = InstancePool()
    try:
        first = Master(system, pool=pool).run().rows()
        taken = {k: list(v) for k, v in pool._free.items()}
        other = Master(system.with_parameters("plant", seed=4), pool=pool).run().rows()
        again = Master(system, pool=pool).run().rows()
        assert {k: list(v) for k, v in pool._free.items()} == taken  # the same three instances throughout
    finally:
        pool.close()
    np.testing.assert_array_equal(first, fresh)
    np.testing.assert_array_equal(again, fresh)
    assert np.max(np.abs(other - fresh)) > 0  # another seed, another run: the pool passed it on


def test_controller_first_output_reflects_the_pose_at_t0(fmu_dir):
    """docs/interfaces.md §1: u(0), applied over [t_0, t_1), is computed from r(t_0) and the pose measured at t_0."""
    from fmpy import read_model_description

    from stage6dof.controller.catalogue import scenario_reference
    from stage6dof.plant_model.kinematics import leg_matrix

    p = load_parameters()
    res = master_run(fmu_dir, "e5", "pid", 0.001, seed=6)
    rows = split_rows(res)
    k_i = np.array(
        [
            float(v.start)
            for v in read_model_description(str(fmu_dir / "PID.fmu")).modelVariables
            if v.name.startswith("k_i_")
        ]
    )
    r0 = scenario_reference("e5", p)(0.0)
    expected = p.actuator.V_bias + k_i * p.value("sample_time") * (leg_matrix(p) @ (r0 - rows["pose_measured"][0]))
    np.testing.assert_allclose(rows["volts"][1], expected, rtol=1e-12)
    assert np.any(rows["pose_measured"][0] != 0)  # the t_0 sample carries noise: it really was read
