"""HIL bridges over loopback UDP (docs/interfaces.md §7): closed loop, injected faults, peer killed, bad datagrams.

Every bridge runs in its own subprocess (one Python process = one GIL: two bridges in
one would starve each other); crafted-datagram peers run in the test process. Each run
is bounded by timeouts. Assertions are on counts, safety and tracking, never on timing
(deadline misses are benchmarks: bench/bench_hil.py).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.defaults import DMPCDefaults
from stage6dof.harness.hil.datagram import RUNNING, STOPPED, decode, encode
from stage6dof.harness.recorder import read_timeseries
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.parameters import load_parameters

ROOT = Path(__file__).resolve().parent.parent
RUN_S = 2.0
# generous: the machine is shared, so a loaded run's watchdog must not fire on scheduling noise
QUIET_WATCHDOG = "5000"


def _free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


class _Proc:
    """A bridge subprocess whose stdout/stderr are read by threads (nothing blocks on a full pipe)."""

    def __init__(self, cmd: list[str]) -> None:
        self.p = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [
            threading.Thread(target=self._read, args=(f, buf), daemon=True)
            for f, buf in ((self.p.stdout, self.out), (self.p.stderr, self.err))
        ]
        for t in self._threads:
            t.start()

    @staticmethod
    def _read(f, buf: list[str]) -> None:
        for line in f:
            buf.append(line)

    def wait_running(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any("running" in line for line in self.err):
                return
            if self.p.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"the bridge did not start running within {timeout} s: {''.join(self.err)}")

    def poll(self) -> int | None:
        return self.p.poll()

    def kill(self) -> None:
        self.p.kill()


@pytest.fixture(scope="module", params=["python", "native"])
def hil_fmus(request: pytest.FixtureRequest) -> Path:
    """The FMU folder a bridge serves: the Python FMUs (the Python bridge) or the native ones
    (``--runner auto`` serves them with the native C runner, harness/hil/runner.py)."""
    return request.getfixturevalue("fmu_dir" if request.param == "python" else "native_fmu_dir")


def _serve(fmu: Path, bind: int, peer: int, *extra: str) -> _Proc:
    cmd = [
        sys.executable,
        "-m",
        "stage6dof.harness",
        "hil",
        "serve",
        "--fmu",
        str(fmu),
        "--bind",
        f"127.0.0.1:{bind}",
        "--peer",
        f"127.0.0.1:{peer}",
        "--connect-timeout",
        "60",
        "--accept-degraded",  # these tests judge counts, safety and tracking; the verdict: tests/test_hil_verdict.py
        *extra,
    ]
    return _Proc(cmd)


def _finish(proc: _Proc, timeout: float) -> tuple[int, str, str]:
    try:
        proc.p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.p.wait()
        raise AssertionError(
            f"bridge did not finish within {timeout} s:\n{''.join(proc.out)}\n{''.join(proc.err)}"
        ) from None
    for t in proc._threads:
        t.join(timeout=5)
    return proc.p.returncode, "".join(proc.out), "".join(proc.err)


def _pair(fmu_dir: Path, tmp: Path, plant_extra: tuple[str, ...] = (), ctrl_extra: tuple[str, ...] = ()):
    cp, pp = _free_ports(2)
    plant = _serve(
        fmu_dir / "StagePlant.fmu",
        pp,
        cp,
        "--duration",
        "30",
        "--stats",
        str(tmp / "plant.json"),
        "--watchdog-periods",
        QUIET_WATCHDOG,
        *plant_extra,
    )
    try:
        ctrl = _serve(
            fmu_dir / "DMPC.fmu",
            cp,
            pp,
            "--scenario",
            "e5",
            "--duration",
            str(RUN_S),
            "--stats",
            str(tmp / "ctrl.json"),
            "--watchdog-periods",
            QUIET_WATCHDOG,
            *ctrl_extra,
        )
        rc_c, out_c, err_c = _finish(ctrl, 120)
        rc_p, out_p, err_p = _finish(plant, 30)
    finally:
        if plant.poll() is None:
            plant.kill()
    assert rc_c == 0, f"controller bridge exited {rc_c}:\n{out_c}\n{err_c}"
    assert rc_p == 0, f"plant bridge exited {rc_p}:\n{out_p}\n{err_p}"
    return json.loads((tmp / "ctrl.json").read_text()), json.loads((tmp / "plant.json").read_text())


def offline_errors(fmu_dir: Path, run_s: float = RUN_S) -> dict[str, dict[str, float]]:
    """Per-axis max and RMS error of the master's offline Jacobi run of E5 with the FMUs of
    ``fmu_dir``, in the bridge's window (SI)."""
    from stage6dof.harness.master import Master
    from stage6dof.harness.scenarios import RunSpec, build_system

    params = load_parameters()
    system = build_system(RunSpec("e5", "dmpc", preview=0, coupling="jacobi", duration_s=run_s), params, fmu_dir)
    result = Master(system).run()
    assert result.status == "ok", result.error
    rows, cols = result.rows(), result.columns
    t = rows[:, 0]
    ref = scenario_reference("e5", params)
    mask = (t >= ref.period_s) & (t < run_s - 1e-12)
    err = ref.sample(t[mask]) - rows[mask][:, [cols.index(f"plant.{a}_meas") for a in POSE_AXES]]
    return {
        a: {"max_error": float(np.max(np.abs(err[:, j]))), "rms_error": float(np.sqrt(np.mean(err[:, j] ** 2)))}
        for j, a in enumerate(POSE_AXES)
    }


@pytest.fixture(scope="module")
def offline(fmu_dir: Path) -> dict[str, dict[str, float]]:
    """The offline Jacobi run's errors (:func:`offline_errors`) with the Python FMUs."""
    return offline_errors(fmu_dir)


# A tracking comparison with the offline run only means something if the loop ran in real
# time: on a machine loaded by other work, a bridge descheduled for tens of ms runs its peer
# on stale data (as real hardware would). Such a run is retried twice, then skipped, naming
# its deadline misses; a run that WAS real time and tracks badly fails.
# A single stall longer than a few ms (the VM pausing a process) makes the other side
# hold or run on stale values that long: a real tracking error of the loop as it ran,
# but not a property of the bridge; such a run is not real time either.
REALTIME_MISS_PCT = 5.0
REALTIME_MAX_STALL_US = 2000.0


def _realtime(ctrl: dict, plant: dict) -> bool:
    return all(
        s["deadline_miss_pct"] is not None
        and s["deadline_miss_pct"] <= REALTIME_MISS_PCT
        and s["loop_jitter_us"]["max"] <= REALTIME_MAX_STALL_US
        and s["step_time_us"]["max"] <= REALTIME_MAX_STALL_US
        for s in (ctrl, plant)
    )


def _tracking_failures(ctrl: dict, offline: dict, factor: float) -> list[str]:
    tr = ctrl["tracking"]
    assert tr["axes"] is not None, tr
    assert tr["window_start_s"] == pytest.approx(1.0)
    bad = []
    for a in ("x", "y"):  # the axes E5 moves
        for key in ("max_error", "rms_error"):
            got, ref = tr["axes"][a][key], offline[a][key]
            if not got <= factor * ref:
                bad.append(f"{a} {key}: HIL {got:.3e} > {factor} x offline Jacobi {ref:.3e}")
    return bad


def _closed_loop(fmu_dir: Path, tmp: Path, offline: dict, factor: float, check, **kw) -> None:
    """Run the pair, check counts/safety (``check``) every time, tracking when the run was real time."""
    notes = []
    for attempt in range(3):
        d = tmp / f"run{attempt}"
        d.mkdir()
        ctrl, plant = _pair(fmu_dir, d, **kw)
        check(ctrl, plant)
        bad = _tracking_failures(ctrl, offline, factor)
        if not bad:
            return
        misses = (
            f"deadline misses {ctrl['deadline_miss_pct']:.1f} % / {plant['deadline_miss_pct']:.1f} %, "
            f"longest stall {max(ctrl['loop_jitter_us']['max'], plant['loop_jitter_us']['max']):.0f} µs"
        )
        assert not _realtime(ctrl, plant), f"real-time run ({misses}) tracks badly: {bad}"
        notes.append(f"{misses}: {bad}")
    pytest.skip(
        f"machine too loaded for a real-time loop (> {REALTIME_MISS_PCT} % misses or a stall over "
        f"{REALTIME_MAX_STALL_US:.0f} µs): {notes}"
    )


def test_two_bridges_close_the_loop(hil_fmus: Path, offline: dict, tmp_path: Path) -> None:
    def check(ctrl: dict, plant: dict) -> None:
        assert ctrl["status"] == "completed" and ctrl["steps"] == int(RUN_S / 1e-4)
        assert plant["status"] == "peer stopped"
        assert ctrl["safe_state_events"] == [] and plant["safe_state_events"] == []
        for s in (ctrl, plant):
            d = s["datagrams"]
            assert d["malformed"] == 0 and d["duplicate"] == 0 and d["out_of_order"] == 0 and d["lost"] == 0
            assert d["received"] > 0 and d["sent"] >= s["steps"]

    _closed_loop(hil_fmus, tmp_path, offline, 2.0, check)


def test_faults_injected_on_the_plant_side(hil_fmus: Path, offline: dict, tmp_path: Path) -> None:
    def check(ctrl: dict, plant: dict) -> None:
        assert ctrl["status"] == "completed" and plant["status"] == "peer stopped"
        assert ctrl["safe_state_events"] == [] and plant["safe_state_events"] == []
        # the injector's faults within the range of sequence numbers the controller saw
        rx = ctrl["datagrams"]
        lo, hi = rx["first_peer_seq"], rx["newest_peer_seq"]
        inj = {k: sum(1 for q in v if lo <= q <= hi) for k, v in plant["injected"]["seqs"].items()}
        sent = hi - lo + 1
        assert sent > 15000 and inj["dropped"] > 1000 and plant["injected"]["spikes"] > 50
        tol = 0.01 * sent
        assert abs(rx["lost"] - inj["dropped"]) <= tol, (rx, inj)
        assert abs(rx["duplicate"] - inj["duplicated"]) <= tol, (rx, inj)
        assert abs(rx["out_of_order"] - inj["reordered"]) <= tol, (rx, inj)
        assert rx["malformed"] == 0

    _closed_loop(
        hil_fmus,
        tmp_path,
        offline,
        3.0,
        check,
        plant_extra=("--inject", "drop=0.1,reorder=0.02,duplicate=0.02,spike=2x0.01", "--seed", "3"),
    )


def test_peer_killed_watchdog_ramps_to_bias(hil_fmus: Path, tmp_path: Path) -> None:
    params = load_parameters()
    cp, pp = _free_ports(2)
    watchdog = 100
    trace, stats = tmp_path / "ctrl.csv", tmp_path / "ctrl.json"
    plant = _serve(hil_fmus / "StagePlant.fmu", pp, cp, "--duration", "30", "--watchdog-periods", QUIET_WATCHDOG)
    ctrl = _serve(
        hil_fmus / "DMPC.fmu",
        cp,
        pp,
        "--scenario",
        "e5",
        "--duration",
        "20",
        "--stats",
        str(stats),
        "--record",
        str(trace),
        "--watchdog-periods",
        str(watchdog),
        "--hold-periods",
        "3000",
    )  # a loaded machine's stalls recover within the hold
    try:
        ctrl.wait_running(90)
        time.sleep(1.0)
        plant.p.send_signal(signal.SIGKILL)
        rc, out, err = _finish(ctrl, 60)
    finally:
        for p in (plant, ctrl):
            if p.poll() is None:
                p.kill()
    assert rc == 3, f"controller should end in the safe state (exit 3), got {rc}:\n{out}\n{err}"
    s = json.loads(stats.read_text())
    assert s["status"] == "safe state"
    events = [e["event"] for e in s["safe_state_events"]]
    assert events[-3:] == ["hold", "ramp", "stopped"], s["safe_state_events"]
    hold = [e for e in s["safe_state_events"] if e["event"] == "hold"][-1]
    stated = watchdog * 1e-4
    assert hold["silent_s"] >= stated
    assert hold["silent_s"] < stated + 0.5  # fires at the first period after the stated time (loaded machine: slack)
    cols, rows = read_timeseries(trace)
    status = rows[:, cols.index("status")]
    v = rows[:, [cols.index(f"send.V_{i}") for i in range(1, 7)]]
    peer_seq = rows[:, cols.index("peer_seq")]
    ramp_rows = np.nonzero(status >= 2)[0]
    assert len(ramp_rows) > 1 and np.all(np.diff(ramp_rows) == 1) and ramp_rows[-1] == len(status) - 1
    last_hold = ramp_rows[0] - 1  # the hold the kill caused ends where the ramp begins
    assert status[last_hold] == 1
    first_hold = last_hold
    while status[first_hold - 1] == 1:
        first_hold -= 1
    assert first_hold > 500, "the peer was killed mid-run, after the loop ran"
    assert status[first_hold - 1] == 0
    assert np.all(peer_seq[first_hold:] == peer_seq[first_hold - 1]), "no datagram after the kill"
    assert np.all(v[first_hold : last_hold + 1] == v[first_hold - 1]), "holding keeps the last output"
    du = np.abs(np.diff(v[first_hold - 1 :], axis=0))  # from the last running output to the end
    bound = np.array(DMPCDefaults.of(params).du_max)
    assert np.all(du <= bound + 1e-9), f"a step exceeded the Δu bound: {du.max(axis=0)} > {bound}"
    assert np.all(v[-1] == params.actuator.V_bias) and status[-1] == 3
    need = int(np.max(np.ceil(np.abs(v[first_hold - 1] - params.actuator.V_bias) / bound)))
    assert len(ramp_rows) <= need + 1, "the ramp takes as many samples as the Δu bound needs, no more"


class _TestPeer:
    """A controller stand-in in the test process: sends crafted datagrams to a plant bridge."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.001)
        self.port = self.sock.getsockname()[1]
        self.seq = 0
        self.got: list[dict] = []

    def send(self, data: bytes, dst: tuple[str, int]) -> None:
        self.sock.sendto(data, dst)

    def good(self, dst: tuple[str, int], values: list[float], status: int = RUNNING) -> None:
        self.send(encode(values, seq=self.seq, echo=-1, time_s=self.seq * 1e-3, status=status), dst)
        self.seq += 1

    def listen(self, max_s: float = 0.02) -> None:
        """Read what has arrived, for at most ``max_s`` (a bridge may send every period)."""
        end = time.monotonic() + max_s
        try:
            while time.monotonic() < end:
                self.got.append(decode(self.sock.recv(4096)))
        except (TimeoutError, BlockingIOError):
            pass

    def close(self) -> None:
        self.sock.close()


def test_malformed_datagrams_are_counted_and_never_applied(hil_fmus: Path, tmp_path: Path) -> None:
    peer = _TestPeer()
    (pp,) = _free_ports(1)
    stats, trace = tmp_path / "plant.json", tmp_path / "plant.csv"
    plant = _serve(
        hil_fmus / "StagePlant.fmu",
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
        for _ in range(50):  # link up: the bridge synchronises on our first datagrams and starts running
            peer.good(dst, bias)
            time.sleep(0.002)
        end = time.monotonic() + 30  # a loaded machine: keep the link alive until the bridge says running
        while time.monotonic() < end and not any(d["status"] == RUNNING for d in peer.got):
            peer.listen()
            peer.good(dst, bias)
        assert any(d["status"] == RUNNING for d in peer.got), "the plant bridge did not start running"
        crafted = {
            "short": encode([100.0] * 6, seq=10_000)[:60],
            "magic": encode([100.0] * 6, seq=10_001, magic=1234.0),
            "version": encode([100.0] * 6, seq=10_002, version=2),
            "count": encode([100.0] * 7, seq=10_003),
            "nan": encode([100.0] * 5 + [math.nan], seq=10_004),
        }
        for _round in range(3):
            for data in crafted.values():
                peer.send(data, dst)
                time.sleep(0.001)
                peer.good(dst, bias)
                time.sleep(0.002)
        for _ in range(30):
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
    assert s["status"] == "peer stopped"
    by = s["datagrams"]["malformed_by_reason"]
    for reason in crafted:
        assert by[reason] == 3, (reason, by)
    assert s["datagrams"]["malformed"] == 15
    cols, rows = read_timeseries(trace)
    applied = rows[:, [cols.index(f"recv.V_{i}") for i in range(1, 7)]]
    assert np.all(applied == 50.0), "a malformed datagram's 100 V was applied"
    assert s["datagrams"]["newest_peer_seq"] < 10_000


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        ({"version": 2}, ("version 2", "version 1")),
        ({"count": 4}, ("sends 4 values", "receives 6")),
    ],
)
def test_first_datagram_mismatch_stops_the_bridge(hil_fmus: Path, tmp_path: Path, bad: dict, words: tuple) -> None:
    peer = _TestPeer()
    (pp,) = _free_ports(1)
    stats = tmp_path / "plant.json"
    plant = _serve(hil_fmus / "StagePlant.fmu", pp, peer.port, "--duration", "30", "--stats", str(stats))
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end and not peer.got:
            peer.listen()
            if plant.poll() is not None:
                break
        values = [50.0] * 6
        if "count" in bad:
            values = values[: bad["count"]]
        peer.send(encode(values, version=bad.get("version", 1)), ("127.0.0.1", pp))
        rc, out, err = _finish(plant, 30)
    finally:
        peer.close()
        if plant.poll() is None:
            plant.kill()
    assert rc == 2, f"{out}\n{err}"
    for w in words:
        assert w in err, err
    s = json.loads(stats.read_text())
    assert s["status"] == "error" and words[0] in s["error"]
