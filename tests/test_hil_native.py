"""HIL bridges of the native FMUs (docs/interfaces.md §7): ``stage6dof hil serve --fmu build/fmus/native/…``.

A native plant bridge and a native DMPC bridge, each in its own process, close the loop
over loopback UDP, as tests/test_hil_loop.py does for the Python FMUs (its helpers: the
pair, the counts, the retry-then-skip of the tracking comparison on a machine too loaded
to run in real time). The tracking is compared with our master's offline Jacobi run of
the same native FMUs. A malformed datagram sent to a native plant bridge is counted and
never applied.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.harness.hil.datagram import RUNNING, STOPPED, encode
from stage6dof.harness.master import Master
from stage6dof.harness.recorder import read_timeseries
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.plant_model.conventions import POSE_AXES as AXES
from stage6dof.plant_model.parameters import load_parameters
from tests.test_hil_loop import RUN_S, _closed_loop, _finish, _free_ports, _serve, _TestPeer


@pytest.fixture(scope="module")
def offline_native(fmu_dir: Path, native_fmu_dir: Path) -> dict[str, dict[str, float]]:
    """Per-axis max and RMS error of the master's offline Jacobi run of the native FMUs (SI)."""
    params = load_parameters()
    spec = RunSpec("e5", "dmpc", preview=0, coupling="jacobi", duration_s=RUN_S, fmu_kind="native")
    result = Master(build_system(spec, params, fmu_dir)).run()
    assert result.status == "ok", result.error
    rows, cols = result.rows(), result.columns
    t = rows[:, 0]
    ref = scenario_reference("e5", params)
    mask = (t >= ref.period_s) & (t < RUN_S - 1e-12)
    err = ref.sample(t[mask]) - rows[mask][:, [cols.index(f"plant.{a}_meas") for a in AXES]]
    return {
        a: {"max_error": float(np.max(np.abs(err[:, j]))), "rms_error": float(np.sqrt(np.mean(err[:, j] ** 2)))}
        for j, a in enumerate(AXES)
    }


def test_two_native_bridges_close_the_loop(native_fmu_dir: Path, offline_native: dict, tmp_path: Path) -> None:
    def check(ctrl: dict, plant: dict) -> None:
        assert ctrl["status"] == "completed" and ctrl["steps"] == int(RUN_S / 1e-4)
        assert plant["status"] == "peer stopped"
        assert ctrl["safe_state_events"] == [] and plant["safe_state_events"] == []
        for s, name in ((ctrl, "DMPC.fmu"), (plant, "StagePlant.fmu")):
            assert s["bridge"]["fmu"] == str(native_fmu_dir / name)
            d = s["datagrams"]
            assert d["malformed"] == 0 and d["duplicate"] == 0 and d["out_of_order"] == 0 and d["lost"] == 0
            assert d["received"] > 0 and d["sent"] >= s["steps"]

    _closed_loop(native_fmu_dir, tmp_path, offline_native, 2.0, check)


def test_two_fmi3_bridges_close_the_loop(fmi3_fmu_dir: Path, offline_native: dict, tmp_path: Path) -> None:
    """The bridge opens FMI 3.0 FMUs through the same instance protocol: the FMI 3.0 plant and
    DMPC (array variables, seen as the FMI 2.0 scalars) close the loop as the native ones do."""

    def check(ctrl: dict, plant: dict) -> None:
        assert ctrl["status"] == "completed" and ctrl["steps"] == int(RUN_S / 1e-4)
        assert plant["status"] == "peer stopped"
        assert ctrl["safe_state_events"] == [] and plant["safe_state_events"] == []
        assert ctrl["bridge"]["fmu"] == str(fmi3_fmu_dir / "DMPC.fmu") and ctrl["bridge"]["warm_up_steps"] > 0
        assert plant["bridge"]["signals"]["send"] == [f"{a}_meas" for a in AXES]
        for s in (ctrl, plant):
            d = s["datagrams"]
            assert d["malformed"] == 0 and d["received"] > 0 and d["sent"] >= s["steps"]

    _closed_loop(fmi3_fmu_dir, tmp_path, offline_native, 2.0, check)


def test_native_plant_bridge_counts_malformed_datagrams_and_never_applies_them(
    native_fmu_dir: Path, tmp_path: Path
) -> None:
    peer = _TestPeer()
    (pp,) = _free_ports(1)
    stats, trace = tmp_path / "plant.json", tmp_path / "plant.csv"
    plant = _serve(
        native_fmu_dir / "StagePlant.fmu",
        pp,
        peer.port,
        "--duration",
        "30",
        "--stats",
        str(stats),
        "--record",
        str(trace),
        "--watchdog-periods",
        "20000",
    )
    dst = ("127.0.0.1", pp)
    bias = [50.0] * 6
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end and not peer.got:  # the bridge's holding datagrams: it is up
            peer.listen()
            assert plant.poll() is None, "".join(plant.err)
        assert peer.got, "the plant bridge never answered"
        end = time.monotonic() + 30
        while time.monotonic() < end and not any(d["status"] == RUNNING for d in peer.got):
            peer.good(dst, bias)
            time.sleep(0.002)
            peer.listen(0.002)
        assert any(d["status"] == RUNNING for d in peer.got), "the plant bridge did not start running"
        crafted = [encode([100.0] * 5 + [math.nan], seq=10_000), encode([100.0] * 7, seq=10_001)]
        for data in crafted:
            peer.send(data, dst)
            time.sleep(0.001)
            peer.good(dst, bias)
            time.sleep(0.002)
        for _ in range(3):
            peer.good(dst, bias, status=STOPPED)
        rc, out, err = _finish(plant, 60)
    finally:
        peer.close()
        if plant.poll() is None:
            plant.kill()
    assert rc == 0, f"{out}\n{err}"
    s = json.loads(stats.read_text())
    assert s["status"] == "peer stopped" and s["bridge"]["fmu"] == str(native_fmu_dir / "StagePlant.fmu")
    by = {k: v for k, v in s["datagrams"]["malformed_by_reason"].items() if v}
    assert by == {"nan": 1, "count": 1} and s["datagrams"]["malformed"] == 2, s["datagrams"]
    cols, rows = read_timeseries(trace)
    applied = rows[:, [cols.index(f"recv.V_{i}") for i in range(1, 7)]]
    assert np.all(applied == 50.0), "a malformed datagram's 100 V was applied"
    moved = rows[:, cols.index("send.x_meas")]
    assert np.all(np.isfinite(moved)) and len(rows) > 10  # the native plant stepped and measured
