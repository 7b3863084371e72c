"""The FMUs in independent importers: libcosimpy (libcosim) and fmpy's SSP simulator (docs/interfaces.md §1, §5).

libcosim couples Jacobi and copies the connected outputs' values into the inputs before
the first step (docs/toolchain.md): the loop equals the direct loop's Jacobi variant and our
master's Jacobi run to 1e-12, both assembled by hand and from our exported .ssp. fmpy's
SSP simulator starts every connected input at 0 and stamps each row one step early: it
equals our master's Jacobi run started the same way (``start_inputs="zero"``).
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system, export_ssp
from stage6dof.harness.ssp import parameter_set
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.parameters import load_parameters
from tests.loops import direct_run, master_run, rel_err, split_rows

libcosim = pytest.importorskip("libcosimpy")

from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

DURATION = 0.12
STEP_NS = 100_000
SEED = 4
N = int(round(DURATION / 1e-4))

log_output_level(CosimLogLevel.ERROR)


def _observe(ex: CosimExecution, plant: int, ctrl: int, vr_pose: list[int], vr_v: list[int]) -> np.ndarray:
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    rows = []
    for _ in range(N):
        assert ex.step()
        rows.append(obs.last_real_values(plant, vr_pose) + obs.last_real_values(ctrl, vr_v))
    return np.array(rows)


def _vrs(fmu_dir, name: str) -> dict[str, int]:
    return {v.name: v.valueReference for v in read_model_description(str(fmu_dir / f"{name}.fmu")).modelVariables}


@pytest.mark.parametrize(("controller", "preview"), [("dmpc", 0), ("dmpc", 10), ("pid", 0)])
def test_libcosim_loop_equals_direct_jacobi(fmu_dir, controller, preview):
    ctrl_fmu = "DMPC" if controller == "dmpc" else "PID"
    ex = CosimExecution.from_step_size(STEP_NS)
    idx, vr = {}, {}
    for name, fmu in (("controller", ctrl_fmu), ("plant", "StagePlant"), ("trajectory", "Trajectory")):
        idx[name] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_dir / f"{fmu}.fmu"), instance_name=name))
        vr[name] = _vrs(fmu_dir, fmu)
    ex.integer_initial_value(idx["plant"], vr["plant"]["seed"], SEED)
    ex.integer_initial_value(idx["trajectory"], vr["trajectory"]["scenario"], 5)
    ex.integer_initial_value(idx["trajectory"], vr["trajectory"]["lead_samples"], preview)
    if controller == "dmpc":
        ex.integer_initial_value(idx["controller"], vr["controller"]["preview_samples"], preview)

    def connect(s: str, sv: str, t: str, tv: str) -> None:
        assert ex.connect_real_variables(idx[s], vr[s][sv], idx[t], vr[t][tv]) == 0

    for a in POSE_AXES:
        connect("trajectory", f"{a}_ref", "controller", f"{a}_ref")
        connect("plant", f"{a}_meas", "controller", f"{a}_meas")
    for i in range(1, 7):
        connect("controller", f"V_{i}", "plant", f"V_{i}")
    pose = [vr["plant"][a] for a in POSE_AXES] + [vr["plant"][f"{a}_meas"] for a in POSE_AXES]
    rows = _observe(ex, idx["plant"], idx["controller"], pose, [vr["controller"][f"V_{i}"] for i in range(1, 7)])
    direct = direct_run("e5", controller, DURATION + 1e-4, preview=preview, coupling="jacobi", seed=SEED)
    # libcosim's row k holds the values after step k, at t_{k+1}
    assert rel_err(rows[:, :6], direct.pose_true[1:]) <= 1e-12
    assert rel_err(rows[:, 6:12], direct.pose_measured[1:]) <= 1e-12
    assert rel_err(rows[:, 12:], direct.volts[1:]) <= 1e-12
    assert np.ptp(rows[:, 0]) > 1e-7


@pytest.fixture(scope="module")
def ssp_file(fmu_dir, tmp_path_factory):
    return export_ssp(
        tmp_path_factory.mktemp("ssp") / "loop.ssp",
        fmu_dir=fmu_dir,
        controller="dmpc",
        scenario="e5",
        preview=0,
        stop_s=DURATION,
        seed=SEED,
    )


def test_ssp_runs_in_libcosim_and_equals_master_jacobi(fmu_dir, ssp_file):
    ex = CosimExecution.from_ssp_file(str(ssp_file), step_size=STEP_NS)
    infos = {s.name.decode(): s.index for s in ex.slave_infos()}
    vr_p, vr_c = _vrs(fmu_dir, "StagePlant"), _vrs(fmu_dir, "DMPC")
    pose = [vr_p[a] for a in POSE_AXES] + [vr_p[f"{a}_meas"] for a in POSE_AXES]
    rows = _observe(ex, infos["plant"], infos["controller"], pose, [vr_c[f"V_{i}"] for i in range(1, 7)])
    ours = split_rows(master_run(fmu_dir, "e5", "dmpc", DURATION, preview=0, coupling="jacobi", seed=SEED))
    assert rel_err(rows[:, :6], ours["pose_true"][1:]) <= 1e-12
    assert rel_err(rows[:, 6:12], ours["pose_measured"][1:]) <= 1e-12
    assert rel_err(rows[:, 12:], ours["volts"][1:]) <= 1e-12


def test_ssp_runs_in_fmpy_and_equals_master_jacobi_started_at_zero(fmu_dir, ssp_file):
    from fmpy.ssp.simulation import simulate_ssp

    p = load_parameters()
    desc = build_system(RunSpec("e5", "dmpc", preview=0, duration_s=DURATION, coupling="jacobi", seed=SEED), p, fmu_dir)
    res = simulate_ssp(str(ssp_file), stop_time=DURATION, step_size=1e-4, parameter_set=parameter_set(desc))
    ours = split_rows(Master(desc, start_inputs="zero").run())
    n = min(len(res), ours["t"].size - 1)
    # fmpy's row stamped t_k holds the values after the step from t_k: our row k+1
    for j, a in enumerate(POSE_AXES):
        assert rel_err(res[f"controller.{a}_meas"][:n], ours["pose_measured"][1 : n + 1, j]) <= 1e-12
    for i in range(6):
        assert rel_err(res[f"plant.V_{i + 1}"][:n], ours["volts"][1 : n + 1, i]) <= 1e-12
    # the zero start matters (0 V, not the 50 V bias, for one step): the copied start differs
    copied = split_rows(Master(desc, start_inputs="copy").run())
    assert rel_err(copied["pose_true"][1 : n + 1], ours["pose_true"][1 : n + 1]) > 1e-6


def test_master_runs_an_ssp_file_as_its_system_description(fmu_dir, ssp_file):
    """``stage6dof simulate loop.ssp``: the master reads the .ssp (Jacobi, as SSP tools do)."""
    from stage6dof.harness.system_io import load_system

    desc = load_system(ssp_file)
    assert desc.coupling == "jacobi" and desc.step_s == pytest.approx(1e-4)
    assert {c.name for c in desc.components} == {"controller", "plant", "trajectory"}
    assert dict(desc.component("plant").parameters)["seed"] == SEED
    ours = split_rows(Master(desc).run())
    built = split_rows(master_run(fmu_dir, "e5", "dmpc", DURATION, preview=0, coupling="jacobi", seed=SEED))
    np.testing.assert_array_equal(ours["pose_true"], built["pose_true"])
    np.testing.assert_array_equal(ours["volts"], built["volts"])
