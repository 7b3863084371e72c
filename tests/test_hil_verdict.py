"""A HIL run judges its own data (docs/running.md §4): the verdict, its exit status, ``--accept-degraded``,
the connect phase's counts apart, summarised events, and a peer gone in the connect phase."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from stage6dof.harness.hil.cli import EVENTS_SHOWN, _event_lines
from stage6dof.harness.hil.datagram import HOLDING, RUNNING, STOPPED
from stage6dof.harness.hil.verdict import DEGRADED_EXIT, RailCounter, connect_counts_apart, judge
from stage6dof.plant_model.parameters import load_parameters
from tests.test_hil_loop import _finish, _free_ports, _Proc, _TestPeer

LIMITS = {"deadline misses": 0, "stale periods": 0, "saturated rows": 0}


def test_judge_names_each_count_past_its_limit():
    ok, line = judge("completed", {**LIMITS, "deadline misses": 10}, 20000, "periods", accept=False)
    assert not ok and line.startswith("verdict: OK") and "deadline misses 10 of 20000 periods (0.05 %" in line
    bad, line = judge(
        "completed", {**LIMITS, "deadline misses": 20000, "saturated rows": 6800}, 20000, "periods", False
    )
    assert bad and line.startswith("verdict: DEGRADED (deadline misses 100 % > 1 %, saturated rows 34 % > 1 %)")
    assert f"exit {DEGRADED_EXIT}" in line and "stale periods 0 of 20000" in line and "\n" not in line
    bad, line = judge("peer stopped", {**LIMITS, "stale periods": 9888}, 11502, "rows", accept=True)
    assert bad and "accepted with --accept-degraded: exit 0" in line and "stale periods 86 % > 1 %" in line
    judged, line = judge("safe state", {**LIMITS, "stale periods": 9888}, 11502, "rows", accept=False)
    assert not judged and line.startswith("verdict: SAFE STATE")


def test_rail_counter_counts_the_periods_at_a_rail():
    c = RailCounter(["x_meas", "V_1", "V_2"], (0.0, 100.0))
    for values in ([1.0, 50.0, 50.0], [1.0, 99.95, 50.0], [1e9, 50.0, 0.0], [-1e9, 50.0, 50.0]):
        c.count(values)
    assert c.rows == 2  # a pose far outside the rails is not a voltage
    plant = RailCounter(["V_1", "V_2"], (0.0, 100.0))
    head = (0,) * 7
    for fresh, newest in ((True, (*head, 100.0, 50.0)), (False, None), (True, (*head, 50.0, 50.0)), (False, None)):
        plant.count_received(fresh, newest)
    assert plant.rows == 2  # a held datagram counts as what it holds
    assert RailCounter(["V_1"], None).at_rail([100.0]) is False  # no rails known: nothing counted


def test_connect_counts_apart_keeps_sequence_numbers():
    total = {"sent": 900, "received": 880, "lost": 3, "first_peer_seq": 0, "newest_peer_seq": 879, "by": {"x": 1}}
    run = connect_counts_apart(total, {"sent": 200, "received": 180, "lost": 1, "first_peer_seq": 0})
    assert run == {"sent": 700, "received": 700, "lost": 2, "first_peer_seq": 0, "newest_peer_seq": 879, "by": {"x": 1}}


def test_repeated_events_are_summarised():
    events = [{"time_s": 0.1 * i, "event": ("hold", "recovered")[i % 2], "reason": "r"} for i in range(26)]
    lines = _event_lines(events)
    assert len(lines) == 2 * EVENTS_SHOWN + 2
    assert "… hold: 10 more (13 in all, the last at t = 2.4000 s" in lines[-2]
    assert "… recovered: 10 more (13 in all, the last at t = 2.5000 s" in lines[-1]


def _plant(fmu_dir: Path, port: int, peer: int, stats: Path, *extra: str) -> _Proc:
    cmd = [sys.executable, "-m", "stage6dof.harness", "hil", "serve", "--fmu", str(fmu_dir / "StagePlant.fmu")]
    cmd += ["--bind", f"127.0.0.1:{port}", "--peer", f"127.0.0.1:{peer}", "--connect-timeout", "60"]
    return _Proc(cmd + ["--duration", "30", "--stats", str(stats), "--watchdog-periods", "20000", *extra])


def _wait_answer(peer: _TestPeer, plant: _Proc) -> None:
    end = time.monotonic() + 90
    while time.monotonic() < end and not peer.got:
        peer.listen()
        assert plant.poll() is None, "".join(plant.err)
    assert peer.got, "the plant bridge never answered"


def _start_running(peer: _TestPeer, plant: _Proc, dst: tuple[str, int], values: list[float]) -> None:
    end = time.monotonic() + 30
    while time.monotonic() < end and not any(d["status"] == RUNNING for d in peer.got):
        peer.good(dst, values)
        time.sleep(0.002)
        peer.listen(0.002)
    assert any(d["status"] == RUNNING for d in peer.got), "the plant bridge did not start running"


@pytest.mark.parametrize("accept", [False, True])
def test_a_peer_that_stalls_on_the_rails_ends_degraded(fmu_dir: Path, tmp_path: Path, accept: bool) -> None:
    """The peer drives every leg at V_max, sends every 2 ms (20 periods) and stalls 0.3 s: stale and saturated."""
    v_max = load_parameters().actuator.V_max
    peer, (port,) = _TestPeer(), _free_ports(1)
    stats = tmp_path / "plant.json"
    plant = _plant(fmu_dir, port, peer.port, stats, *(["--accept-degraded"] if accept else []))
    dst = ("127.0.0.1", port)
    try:
        _wait_answer(peer, plant)
        _start_running(peer, plant, dst, [v_max] * 6)
        for _ in range(100):
            peer.good(dst, [v_max] * 6)
            time.sleep(0.002)
        time.sleep(0.3)  # the stall: fewer periods than the watchdog, so no safe state
        for _ in range(3):
            peer.good(dst, [v_max] * 6, status=STOPPED)
        rc, out, err = _finish(plant, 60)
    finally:
        peer.close()
        if plant.poll() is None:
            plant.kill()
    s = json.loads(stats.read_text())
    assert s["status"] == "peer stopped" and s["safe_state_events"] == []
    assert s["saturated_rows"] >= 0.9 * s["steps"] and s["datagrams"]["stale_periods"] >= 0.9 * s["steps"]
    verdict = [line for line in out.splitlines() if line.startswith("verdict:")]
    assert len(verdict) == 1 and s["verdict"] == verdict[0], out
    assert "stale periods" in verdict[0] and "saturated rows" in verdict[0] and "> 1 %" in verdict[0]
    assert rc == (0 if accept else DEGRADED_EXIT), f"{out}\n{err}"
    assert ("accepted with --accept-degraded" in verdict[0]) == accept
    run, both = s["run_datagrams"], s["datagrams"]
    assert run["received"] + s["connect"]["datagrams"]["received"] == both["received"]
    assert "connect phase:" in out and "run: datagrams sent" in out


@pytest.mark.parametrize("ending", ["silent", "stopped"])
def test_a_peer_gone_in_the_connect_phase_ends_it_promptly(fmu_dir: Path, tmp_path: Path, ending: str) -> None:
    """Linked, never running, then silent (or stopped): the plant says so at once, not after --connect-timeout."""
    peer, (port,) = _TestPeer(), _free_ports(1)
    plant = _plant(fmu_dir, port, peer.port, tmp_path / "plant.json")
    dst = ("127.0.0.1", port)
    try:
        _wait_answer(peer, plant)
        for _ in range(50):
            peer.good(dst, [50.0] * 6, status=HOLDING)
            time.sleep(0.002)
        if ending == "stopped":
            for _ in range(3):
                peer.good(dst, [50.0] * 6, status=STOPPED)
        t0 = time.monotonic()
        rc, out, err = _finish(plant, 60)
        waited = time.monotonic() - t0
    finally:
        peer.close()
        if plant.poll() is None:
            plant.kill()
    assert rc == 2, f"{out}\n{err}"
    words = "fell silent during the connect phase" if ending == "silent" else "reported stopped during the connect"
    assert words in err and "--align" not in err, err
    assert waited < 30, f"waited {waited:.1f} s: the connect timeout (60 s), not the peer's absence"
