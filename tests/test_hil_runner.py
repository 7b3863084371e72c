"""The native HIL runner (harness/hil/runner.py, harness/hil/c/): no Python in its process, the
bridge's statistics plus its own, FMI 2.0 and 3.0, the plan it is given, its refusals.

The hostile cases and the closed loop of the Python bridge run against it too
(tests/test_hil_hostile.py, tests/test_hil_loop.py: fixture ``hil_fmus``). Timing figures are
benchmarks (bench/bench_hil_runner.py), never asserted here.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.harness.cli import main as cli_main
from stage6dof.harness.hil.runner import HISTOGRAM_EDGES_US, histogram, is_native_fmu
from stage6dof.harness.hil.runner_build import build_runner
from stage6dof.harness.hil.runner_cli import choose_runner
from stage6dof.harness.hil.runner_plan import FmuView, io_block
from stage6dof.plant_model.conventions import POSE_MEAS, VOLTAGES
from tests.test_hil_loop import (
    QUIET_WATCHDOG,
    _finish,
    _free_ports,
    _realtime,
    _serve,
    _tracking_failures,
    offline_errors,
)

RUN_S = 3.0


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _runner_maps(proc, model: str, timeout: float = 90.0) -> str:
    """The memory map of the runner process the bridge command started (its child), once it has
    loaded the FMU's library (or the last map read, if it never does)."""
    end, maps = time.monotonic() + timeout, ""
    while time.monotonic() < end:
        for child in _children(proc.p.pid):
            try:
                if Path(f"/proc/{child}/exe").resolve().name.startswith("s6d_runner"):
                    maps = Path(f"/proc/{child}/maps").read_text()
            except OSError:
                continue
            if f"/{model}.so" in maps:
                return maps
        time.sleep(0.05)
    assert maps, f"no runner process under the bridge command within {timeout} s: {''.join(proc.err)}"
    return maps


@pytest.fixture(scope="module", params=["native", "fmi3"])
def native_pair(request: pytest.FixtureRequest, native_fmu_dirs: dict, tmp_path_factory) -> dict:
    """A native StagePlant and a native DMPC runner closing the loop for 3 s of E5 on loopback."""
    folder = native_fmu_dirs[request.param]
    tmp = tmp_path_factory.mktemp(f"runner_{request.param}")
    cp, pp = _free_ports(2)
    plant = _serve(
        folder / "StagePlant.fmu",
        pp,
        cp,
        *("--duration", "40", "--stats", str(tmp / "plant.json"), "--watchdog-periods", QUIET_WATCHDOG),
    )
    ctrl = None
    try:
        ctrl = _serve(
            folder / "DMPC.fmu",
            cp,
            pp,
            *("--scenario", "e5", "--duration", str(RUN_S), "--stats", str(tmp / "ctrl.json")),
            *("--watchdog-periods", QUIET_WATCHDOG),
        )
        maps = {"plant": _runner_maps(plant, "StagePlant"), "controller": _runner_maps(ctrl, "DMPC")}
        rc_c, out_c, err_c = _finish(ctrl, 120)
        rc_p, out_p, err_p = _finish(plant, 60)
    finally:
        for p in (plant, ctrl):
            if p is not None and p.poll() is None:
                p.kill()
    assert rc_c == 0, f"{out_c}\n{err_c}"
    assert rc_p == 0, f"{out_p}\n{err_p}"
    return {
        "kind": request.param,
        "folder": folder,
        "maps": maps,
        "ctrl": json.loads((tmp / "ctrl.json").read_text()),
        "plant": json.loads((tmp / "plant.json").read_text()),
    }


def test_no_libpython_in_either_runner_process(native_pair: dict) -> None:
    for side, maps in native_pair["maps"].items():
        model = "DMPC" if side == "controller" else "StagePlant"
        assert f"/{model}.so" in maps, f"the {side} runner's map does not show its FMU: the check would be blind"
        assert "libpython" not in maps and "python3" not in maps, f"Python in the {side} runner's process"


def test_the_native_pair_runs_the_whole_scenario_and_reports_the_bridge_statistics(native_pair: dict) -> None:
    ctrl, plant = native_pair["ctrl"], native_pair["plant"]
    assert ctrl["status"] == "completed" and ctrl["steps"] == int(round(RUN_S / 1e-4))
    assert plant["status"] == "peer stopped" and ctrl["safe_state_events"] == plant["safe_state_events"] == []
    for s in (ctrl, plant):
        b = s["bridge"]
        assert b["runner"] == "native" and b["fmi_version"] == ("3.0" if native_pair["kind"] == "fmi3" else "2.0")
        d = s["datagrams"]
        assert d["malformed"] == d["duplicate"] == d["out_of_order"] == d["lost"] == 0 and d["received"] > 0
        assert d["sent"] >= s["steps"] and s["fmu_steps"] == s["steps"]
        hist = s["jitter_histogram"]
        assert hist["edges_us"] == list(HISTOGRAM_EDGES_US) and sum(hist["counts"]) == s["steps"]
        floor = s["vm_floor"]
        assert floor["periods"] == 10_000 and 0 <= floor["deadline_misses"] <= floor["periods"]
        assert sum(floor["jitter_histogram"]["counts"]) == floor["periods"]
        assert set(s["realtime"]) >= {"cpu", "mlock", "scheduler", "spin_us", "floor_periods", "floor_misses"}
        assert s["step_time_us"]["p50"] <= s["step_time_us"]["p99"] <= s["step_time_us"]["max"]


@pytest.fixture(scope="module")
def offline_native(native_fmu_dirs: dict) -> dict:
    """`stage6dof run --fmu-kind native` of E5, Jacobi (the link's one sample), per-axis errors."""
    return offline_errors(native_fmu_dirs["native"], RUN_S)


def test_the_native_pair_tracks_like_the_offline_native_run(native_pair: dict, offline_native: dict) -> None:
    ctrl, plant = native_pair["ctrl"], native_pair["plant"]
    bad = _tracking_failures(ctrl, offline_native, 1.2)
    if bad and not _realtime(ctrl, plant):
        pytest.skip(f"machine too loaded for a real-time loop ({ctrl['deadline_miss_pct']:.1f} % misses): {bad}")
    assert not bad, bad


# --- the plan and the choice of runner --------------------------------------------------------


def test_an_fmi3_array_maps_each_scalar_to_its_element(native_fmu_dirs: dict) -> None:
    view = FmuView.of(read_model_description(str(native_fmu_dirs["fmi3"] / "DMPC.fmu")))
    names = list(reversed(POSE_MEAS))
    block = io_block(view, names)
    assert len(block.vrs) == 1 and len(block.init) == 6  # one call with the whole pose_meas[6]
    assert block.index == [5, 4, 3, 2, 1, 0]
    out = io_block(view, VOLTAGES)
    assert out.init == [50.0] * 6 and out.index == list(range(6))  # V's start values, V[0] = V_1


def test_fmi2_scalars_map_one_to_one(native_fmu_dirs: dict) -> None:
    md = read_model_description(str(native_fmu_dirs["native"] / "StagePlant.fmu"))
    block = io_block(FmuView.of(md), VOLTAGES)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    assert block.vrs == [vrs[n] for n in VOLTAGES] and block.index == list(range(6))


def test_auto_picks_native_for_compiled_fmus_and_python_for_python_fmus(fmu_dir: Path, native_fmu_dirs) -> None:
    assert choose_runner("auto", fmu_dir / "DMPC.fmu") == "python" and not is_native_fmu(fmu_dir / "DMPC.fmu")
    for folder in native_fmu_dirs.values():
        assert choose_runner("auto", folder / "StagePlant.fmu") == "native"
    assert choose_runner("python", native_fmu_dirs["native"] / "DMPC.fmu") == "python"


def test_the_jitter_histogram_puts_each_value_in_its_bucket() -> None:
    h = histogram(np.array([0, 999, 1000, 4_999, 10_000_000, 50_000_000]))
    assert h["counts"][0] == 2 and h["counts"][1] == 1 and h["counts"][2] == 1 and h["counts"][-1] == 2
    assert sum(h["counts"]) == 6


def _refused(capsys, *args: str) -> str:
    assert cli_main(["hil", "serve", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_the_native_runner_refuses_a_python_fmu_in_one_line(capsys, fmu_dir: Path) -> None:
    err = _refused(capsys, "--fmu", str(fmu_dir / "StagePlant.fmu"), "--runner", "native")
    assert "Python FMU" in err and "--runner python" in err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--runner", "python", "--fifo", "10"), ("--fifo", "native runner")),
        (("--spin-us", "-1"), ("--spin-us", "-1")),
        (("--fifo", "100"), ("--fifo", "100")),
        (("--floor-s", "nan"), ("--floor-s", "nan")),
    ],
)
def test_bad_runner_options_are_refused(capsys, native_fmu_dirs, args: tuple, words: tuple) -> None:
    err = _refused(capsys, "--fmu", str(native_fmu_dirs["native"] / "StagePlant.fmu"), *args)
    for w in words:
        assert w in err, err


def test_the_runner_compiles_warning_free(tmp_path: Path) -> None:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed: the native runner cannot be built here")
    exe = build_runner(tmp_path / "s6d_runner")  # -Wall -Wextra -Werror: a warning fails the build
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 2 and "usage: s6d_runner PLAN" in proc.stderr


@pytest.mark.parametrize("caps", ["without CAP_SYS_NICE", "as root"])
def test_the_runner_says_plainly_whether_sched_fifo_was_granted(native_fmu_dirs, tmp_path: Path, caps: str) -> None:
    drop = caps.startswith("without")
    if drop and shutil.which("setpriv") is None:
        pytest.skip("setpriv (util-linux) not installed: cannot drop CAP_SYS_NICE")
    if not drop and os.geteuid() != 0:
        pytest.skip("not root: SCHED_FIFO cannot be granted here")
    bind, peer = _free_ports(2)
    stats = tmp_path / "plant.json"
    fmu = native_fmu_dirs["native"] / "StagePlant.fmu"
    cmd = [sys.executable, "-m", "stage6dof.harness", "hil", "serve", "--fmu", str(fmu), "--bind", f"127.0.0.1:{bind}",
           "--peer", f"127.0.0.1:{peer}", "--fifo", "10", "--floor-s", "0.1", "--connect-timeout", "0.5",
           "--stats", str(stats)]  # fmt: skip
    if drop:
        cmd = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", *cmd]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 2 and "no valid datagram from the peer" in proc.stderr, proc.stderr  # no peer here
    s = json.loads(stats.read_text())
    sched = s["realtime"]["scheduler"]
    if drop:
        assert sched.startswith("SCHED_OTHER: SCHED_FIFO priority 10 refused by the system"), sched
        assert "SCHED_FIFO priority 10 refused by the system" in proc.stderr
    else:
        assert sched == "SCHED_FIFO priority 10" and "refused" not in proc.stderr
    assert s["vm_floor"]["periods"] == 1000  # the runner went on: floor measured, connect tried
