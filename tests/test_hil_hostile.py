"""The HIL bridge against hostile datagrams and its own failures (docs/interfaces.md §7).

Unit level: every header field validated (none raises, each bad one named), the
sequence window and its re-synchronisation, datagrams from other addresses. Bridge level
(each bridge in a subprocess, crafted peers in this process): hostile headers, foreign
senders and forged sequence numbers (also as the very first datagram) between valid
traffic, on the plant and on the controller side; a flood of 50 000 garbage datagrams;
a loop that raises; the PID FMU; command-line refusals. Assertions are on counts and on
what was applied (the ``--record`` trace), never on timing.
"""

from __future__ import annotations

import json
import math
import socket
import sys
import threading
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.cli import main as cli_main
from stage6dof.harness.hil.datagram import (
    COUNTER_LIMIT,
    HEADER_FIELDS,
    MALFORMED_REASONS,
    RUNNING,
    STOPPED,
    Codec,
    ProtocolMismatchError,
    decode,
    encode,
)
from stage6dof.harness.hil.link import Link
from stage6dof.harness.hil.pacing import Schedule
from stage6dof.harness.hil.sequence import (
    DUPLICATE,
    NEWEST,
    OUT_OF_ORDER,
    OUT_OF_WINDOW,
    PENDING,
    SequenceTracker,
)
from stage6dof.harness.recorder import read_timeseries
from stage6dof.plant_model.parameters import parse_parameters
from tests import test_hil_loop
from tests.test_hil_loop import _finish, _free_ports, _Proc, _serve

hil_fmus = test_hil_loop.hil_fmus  # the fixture: Python bridge and native runner alike
INF, NAN = math.inf, math.nan
QUIET = "100000"  # watchdog and hold periods (10 s): a loaded machine's stalls of the test peer never fire them
BIG = 2.0**53  # the first number a counter may not reach
BAD_HEADERS: list[tuple[str, float]] = [  # (field, value): each makes a datagram malformed, reason "header"
    *[("seq", v) for v in (NAN, INF, -INF, 1e300, 1e19, BIG, -1.0, -1e-300, 1.5)],
    *[("echo", v) for v in (NAN, INF, -INF, 1e300, 1e19, BIG, -2.0, 0.5)],
    *[("time", v) for v in (NAN, INF, -INF, 1e300, 1e19, -1.0, -1e-9)],
    *[("status", v) for v in (NAN, INF, -INF, 1e300, 4.0, -1.0, 0.5)],
]
_KW = {"seq": "seq", "echo": "echo", "time": "time_s", "status": "status"}


def _bad_header(values: list[float], field: str, value: float, seq: int) -> bytes:
    kw = {"seq": seq, _KW[field]: value}
    return encode(values, **kw)


def malformed_kinds(values: list[float], seq: int) -> list[tuple[str, str | None, bytes]]:
    """(reason, header field or None, datagram): every kind of malformed datagram, carrying ``values``."""
    good = encode(values, seq=seq)
    kinds: list[tuple[str, str | None, bytes]] = [
        ("short", None, b""),
        ("short", None, b"\x01" * 7),
        ("short", None, good[:48]),
        ("short", None, good[:-8]),
        ("short", None, good + b"\x00" * 3),
        ("magic", None, encode(values, seq=seq, magic=1234.0)),
        ("magic", None, encode(values, seq=seq, magic=NAN)),
        ("magic", None, encode(values, seq=seq, magic=-INF)),
        ("version", None, encode(values, seq=seq, version=2)),
        ("version", None, encode(values, seq=seq, version=NAN)),
        ("version", None, encode(values, seq=seq, version=INF)),
        ("version", None, encode(values, seq=seq, version=1e300)),
        ("count", None, encode([*values, 1.0], seq=seq)),
        ("count", None, encode(values, seq=seq, count=len(values) - 1)),
        ("count", None, encode(values, seq=seq, count=NAN)),
        ("count", None, encode(values, seq=seq, count=INF)),
        ("count", None, encode(values, seq=seq, count=1e300)),
        ("count", None, encode(values, seq=seq, count=-1.0)),
        ("count", None, encode(values, seq=seq, count=len(values) + 0.5)),
        ("length", None, good + b"\x00" * 8),
        ("length", None, good + b"\x00" * 16),
        ("nan", None, encode([*values[:-1], NAN], seq=seq)),
        ("nan", None, encode([INF, *values[1:]], seq=seq)),
        ("nan", None, encode([*values[:2], -INF, *values[3:]], seq=seq)),
    ]
    kinds += [("header", f, _bad_header(values, f, v, seq)) for f, v in BAD_HEADERS]
    return kinds


def _expected(kinds: list[tuple[str, str | None, bytes]], rounds: int) -> tuple[dict, dict]:
    by_reason = dict.fromkeys(MALFORMED_REASONS, 0)
    by_field = dict.fromkeys(HEADER_FIELDS, 0)
    for reason, f, _ in kinds:
        by_reason[reason] += rounds
        if f is not None:
            by_field[f] += rounds
    return by_reason, by_field


# --- datagram: header fields ------------------------------------------------------------


@pytest.mark.parametrize(("field", "value"), BAD_HEADERS)
def test_every_bad_header_field_is_named_and_nothing_raises(field: str, value: float) -> None:
    c = Codec(2, 2)
    data = _bad_header([1.0, 2.0], field, value, seq=3)
    c.first_check(data, len(data), "peer")  # a bad header is malformed, not another protocol
    assert c.check(data, len(data)) == ("header", ())
    assert c.header_fields == {f: int(f == field) for f in HEADER_FIELDS}


def test_header_fields_at_the_edges_of_their_ranges_are_valid() -> None:
    c = Codec(1, 1)
    for kw in (
        {"seq": 0, "echo": -1, "time_s": 0.0, "status": RUNNING},
        {"seq": BIG - 1, "echo": BIG - 1, "time_s": BIG - 1.0, "status": STOPPED},
        {"seq": -0.0, "echo": 0, "time_s": 1e-300, "status": 2.0},
    ):
        data = encode([0.5], **kw)
        reason, f = c.check(data, len(data))
        assert reason is None and f[7] == 0.5, kw
        assert int(f[2]) >= 0 and f[2] < COUNTER_LIMIT


@pytest.mark.parametrize("kind", range(len(malformed_kinds([1.0] * 6, 0))))
def test_each_malformed_kind_gets_its_reason(kind: int) -> None:
    reason, field, data = malformed_kinds([1.0] * 6, 5)[kind]
    c = Codec(6, 6)
    assert c.check(data, len(data)) == (reason, ())
    assert sum(c.header_fields.values()) == (field is not None)


def test_only_a_real_other_protocol_in_the_first_datagram_stops_the_bridge() -> None:
    c = Codec(6, 6)
    v = [0.0] * 6
    other_protocol = (encode(v, seq=0, version=2), encode([*v, 1.0], seq=0))  # version 2; 7 values, count 7
    for _, _, data in malformed_kinds(v, 0):
        if data in other_protocol:
            with pytest.raises(ProtocolMismatchError):
                c.first_check(data, len(data), "peer")
        else:  # garbage in the version or count field, or a length that contradicts the count
            c.first_check(data, len(data), "peer")


# --- the sequence window ----------------------------------------------------------------


def test_a_forged_first_number_is_never_applied_and_the_real_peer_synchronises() -> None:
    sq = SequenceTracker(window=100, resync_after=4)
    assert sq.take(10**15) == PENDING
    assert [sq.take(s) for s in range(4)] == [PENDING, PENDING, PENDING, NEWEST]
    assert sq.newest == 3 and sq.first_ever == 0 and sq.out_of_window == 1
    assert sq.take(4) == NEWEST and sq.lost == 0 and sq.unique == 5


def test_a_jump_outside_the_window_is_dropped_and_the_window_holds() -> None:
    sq = SequenceTracker(window=100, resync_after=4)
    for s in range(4):
        sq.take(s)
    for forged in (104, 10**6, 2**53 - 1):
        assert sq.take(forged) == OUT_OF_WINDOW
        assert sq.newest == 3
    assert sq.take(103) == NEWEST  # the edge of the window is in
    assert sq.take(50) == OUT_OF_ORDER and sq.take(50) == DUPLICATE
    assert sq.out_of_window == 3 and sq.resyncs == 0 and sq.lost == 103 + 1 - 6


def test_forged_numbers_between_the_peer_datagrams_never_resynchronise() -> None:
    sq = SequenceTracker(window=100, resync_after=3)
    for s in range(3):
        sq.take(s)
    for s in range(3, 200):  # a forger interleaving its own in-order stream
        assert sq.take(10**9 + s) == OUT_OF_WINDOW
        assert sq.take(s) == NEWEST
    assert sq.resyncs == 0 and sq.newest == 199 and sq.lost == 0 and sq.out_of_window == 197


def test_isolated_duplicates_and_reorderings_never_resynchronise() -> None:
    sq = SequenceTracker(window=100, resync_after=3)
    order = [0, 1, 2]
    for s in range(3, 300, 3):
        order += [s + 1, s, s + 1, s + 2]  # s reordered, s+1 duplicated
    for s in order:
        sq.take(s)
    assert sq.resyncs == 0 and sq.newest == 299 and sq.lost == 0
    assert sq.out_of_order == 99 and sq.duplicate == 99


def test_a_forged_number_inside_the_window_is_overtaken_by_the_real_peer() -> None:
    sq = SequenceTracker(window=1000, resync_after=5)
    for s in range(5):
        sq.take(s)
    assert sq.take(900) == NEWEST  # forged, but in the window: indistinguishable from a burst of loss
    codes = [sq.take(s) for s in range(5, 10)]
    assert codes == [OUT_OF_ORDER] * 4 + [NEWEST] and sq.newest == 9 and sq.resyncs == 1


@pytest.mark.parametrize("newest", [50, 50_000])  # the restarted peer lands behind the newest, or out of window
def test_a_restarted_peer_resynchronises(newest: int) -> None:
    sq = SequenceTracker(window=1000, resync_after=5)
    for s in range(newest - 9, newest + 1):
        sq.take(s)
    codes = [sq.take(s) for s in range(5)]
    assert codes[-1] == NEWEST and NEWEST not in codes[:-1]
    assert sq.resyncs == 1 and sq.newest == 4 and sq.first == 0
    assert [sq.take(s) for s in (5, 6, 8)] == [NEWEST] * 3
    assert sq.lost == 1  # 7, in the new stretch


# --- the link: other addresses ----------------------------------------------------------


def _drain(link: Link, expect: int, timeout: float = 3.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.poll(time.perf_counter_ns())
        if link.received + sum(link.malformed.values()) + link.foreign >= expect:
            return
    raise AssertionError(f"{link.counts()} after {timeout} s, expected {expect} datagrams")


def test_datagrams_from_other_addresses_are_counted_and_dropped() -> None:
    peer, other = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (peer, other):
        s.bind(("127.0.0.1", 0))
    link = Link(("127.0.0.1", 0), peer.getsockname(), Codec(2, 2), Schedule(1e-4), resync_after=3)
    try:
        other.sendto(encode([9.0, 9.0], version=7), link.bound)  # would stop the bridge if it came from the peer
        for s in range(5):
            other.sendto(encode([9.0, 9.0], seq=100 + s), link.bound)
            peer.sendto(encode([1.0, 2.0], seq=s), link.bound)
        _drain(link, 11)
        assert link.foreign == 6 and link.foreign_sources == [f"127.0.0.1:{other.getsockname()[1]}"]
        assert link.received == 5 and link.newest_seq == 4 and link.newest[7:] == (1.0, 2.0)
    finally:
        for s in (peer, other):
            s.close()
        link.close()


# --- bridges against crafted peers --------------------------------------------------------


class _Peer:
    """A crafted peer in the test process: its own datagrams (seq 0, 1, …), hostile ones, a foreign socket."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.001)
        self.port = self.sock.getsockname()[1]
        self.foreign_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.foreign_sock.bind(("127.0.0.1", 0))
        self.seq = 0
        self.got: list[dict] = []
        self.dst: tuple[str, int] = ("127.0.0.1", 0)
        self._lock = threading.Lock()
        self._stream: threading.Thread | None = None
        self._streaming = False

    def good(self, values: list[float], status: int = RUNNING) -> int:
        with self._lock:
            s = self.seq
            self.sock.sendto(encode(values, seq=s, echo=-1, time_s=s * 1e-3, status=status), self.dst)
            self.seq += 1
        return s

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dst)

    def foreign(self, data: bytes) -> None:
        self.foreign_sock.sendto(data, self.dst)

    def listen(self, max_s: float = 0.02) -> None:
        end = time.monotonic() + max_s
        try:
            while time.monotonic() < end:
                data = self.sock.recv(65536)
                if len(data) >= 56 and len(data) % 8 == 0:
                    self.got.append(decode(data))
        except (TimeoutError, BlockingIOError):
            pass

    def wait_for_bridge(self, proc: _Proc, timeout: float = 90) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.got:
            self.listen()
            assert proc.poll() is None, "".join(proc.err)
        assert self.got, "the bridge never sent a datagram"

    def stream(self, values: list[float], period_s: float = 1e-3) -> None:
        """Good datagrams every ``period_s`` from a thread, until :meth:`stop_stream`."""

        def loop() -> None:
            while self._streaming:
                self.good(values)
                time.sleep(period_s)

        self._streaming = True
        self._stream = threading.Thread(target=loop, daemon=True)
        self._stream.start()

    def stop_stream(self) -> None:
        self._streaming = False
        if self._stream is not None:
            self._stream.join(timeout=5)

    def close(self) -> None:
        self.stop_stream()
        self.sock.close()
        self.foreign_sock.close()


def _jump(values: list[float], newest: int, kind: int) -> bytes:
    """A well-formed datagram from the peer's address whose number jumps outside the ±10 000 window."""
    if kind == 0:
        return encode(values, seq=newest + 10_001)  # just outside
    if kind == 1:
        return encode(values, seq=newest + 1_000_000)
    if kind == 2:
        return encode(values, seq=2**53 - 1)
    return encode(values, seq=10**15, status=STOPPED)  # a forged stop


JUMP_KINDS = 4


def _hostile_rounds(peer: _Peer, good: list[float], bad: list[float], rounds: int) -> dict[str, int]:
    """Each hostile datagram followed by a good one; returns what was sent, by kind."""
    sent = {"malformed": 0, "foreign": 0, "jumps": 0}
    for _ in range(rounds):
        items = [("malformed", d) for _, _, d in malformed_kinds(bad, peer.seq + 1)]
        items += [("foreign", None)] * 3 + [("jumps", k) for k in range(JUMP_KINDS)]
        for kind, item in items:
            if kind == "malformed":
                peer.raw(item)
            elif kind == "foreign":
                peer.foreign(encode(bad, seq=peer.seq))  # the next number the peer will use
            else:
                peer.raw(_jump(bad, peer.seq - 1, item))  # against the newest the bridge holds
            sent[kind] += 1
            peer.good(good)
            time.sleep(0.0005)
    return sent


def _stats(path: Path) -> dict:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def plant_run(hil_fmus: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A plant bridge whose very first datagram is a forged jump, then valid traffic with hostile datagrams."""
    tmp = tmp_path_factory.mktemp("plant_hostile")
    peer = _Peer()
    (pp,) = _free_ports(1)
    peer.dst = ("127.0.0.1", pp)
    stats, trace = tmp / "plant.json", tmp / "plant.csv"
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
        QUIET,
    )
    bias, bad = [50.0] * 6, [100.0] * 6
    rounds = 2
    try:
        peer.wait_for_bridge(plant)
        peer.raw(encode(bad, seq=5 * 10**14, time_s=0.0))  # the very first datagram: a forged number
        for _ in range(50):
            peer.good(bias)
            time.sleep(0.002)
        end = time.monotonic() + 30  # a loaded machine: keep the link alive until the bridge says running
        while time.monotonic() < end and not any(d["status"] == RUNNING for d in peer.got):
            peer.listen()
            peer.good(bias)
        assert any(d["status"] == RUNNING for d in peer.got), "the plant bridge did not start running"
        sent = _hostile_rounds(peer, bias, bad, rounds)
        for _ in range(30):
            peer.good(bias)
            time.sleep(0.002)
        stop = [peer.good(bias, status=STOPPED) for _ in range(3)]
        rc, out, err = _finish(plant, 60)
    finally:
        peer.close()
        if plant.poll() is None:
            plant.kill()
    return {
        "rc": rc,
        "out": out,
        "err": err,
        "stats": _stats(stats),
        "trace": read_timeseries(trace),
        "sent": sent,
        "rounds": rounds,
        "good": stop[0],  # good datagrams before the stops
        "stop": stop,
    }


def test_plant_bridge_survives_hostile_datagrams_and_stops_on_the_real_stop(plant_run: dict) -> None:
    r = plant_run
    assert r["rc"] == 0, f"{r['out']}\n{r['err']}"
    assert "Traceback" not in r["err"]
    s = r["stats"]
    assert s["status"] == "peer stopped" and s["safe_state_events"] == []
    d = s["datagrams"]
    assert d["newest_peer_seq"] in r["stop"], "the valid peer's stop was applied, no forged one"
    assert d["first_peer_seq"] == 0
    assert d["lost"] == 0 and d["duplicate"] == 0 and d["out_of_order"] == 0 and d["resyncs"] == 0


def test_plant_bridge_counts_each_hostile_datagram_under_its_reason(plant_run: dict) -> None:
    r = plant_run
    d = r["stats"]["datagrams"]
    by_reason, by_field = _expected(malformed_kinds([0.0] * 6, 0), r["rounds"])
    assert d["malformed_by_reason"] == by_reason
    assert d["malformed_header_fields"] == by_field
    assert d["malformed"] == r["sent"]["malformed"]
    assert d["foreign"] == r["sent"]["foreign"] and len(d["foreign_sources"]) == 1
    assert d["out_of_window"] == r["sent"]["jumps"] + 1  # + the forged first datagram
    valid_from_peer = len(r["stop"]) + r["good"] + r["sent"]["jumps"] + 1
    assert valid_from_peer - len(r["stop"]) + 1 <= d["received"] <= valid_from_peer


def test_plant_bridge_applies_none_of_the_hostile_datagrams(plant_run: dict) -> None:
    cols, rows = plant_run["trace"]
    applied = rows[:, [cols.index(f"recv.V_{i}") for i in range(1, 7)]]
    assert len(rows) > 100 and np.all(applied == 50.0), "a hostile datagram's 100 V was applied"
    peer_seq = rows[:, cols.index("peer_seq")]
    assert peer_seq.max() <= plant_run["stop"][-1] and np.all(np.diff(peer_seq) >= 0)


RUN_PERIODS = 1500  # the controller runs at least this long before the peer's stop


@pytest.fixture(scope="module")
def controller_run(hil_fmus: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A DMPC bridge fed by a crafted plant: forged first datagram, hostile datagrams, then the plant's stop."""
    tmp = tmp_path_factory.mktemp("ctrl_hostile")
    peer = _Peer()
    (cp,) = _free_ports(1)
    peer.dst = ("127.0.0.1", cp)
    stats, trace = tmp / "ctrl.json", tmp / "ctrl.csv"
    ctrl = _serve(
        hil_fmus / "DMPC.fmu",
        cp,
        peer.port,
        *("--scenario", "e5", "--duration", "30", "--stats", str(stats), "--record", str(trace)),
        *("--watchdog-periods", QUIET, "--hold-periods", QUIET, "--start-after", "100"),
    )
    zero, bad = [0.0] * 6, [1.0] * 6
    rounds = 2
    try:
        peer.wait_for_bridge(ctrl)
        peer.raw(encode(bad, seq=5 * 10**14, status=STOPPED))  # the very first datagram: a forged stop
        peer.stream(zero)
        end = time.monotonic() + 60
        while time.monotonic() < end and not any(d["status"] == RUNNING for d in peer.got):
            peer.listen()
            assert ctrl.poll() is None, "".join(ctrl.err)
        assert any(d["status"] == RUNNING for d in peer.got), "the controller bridge did not start running"
        peer.stop_stream()
        first = max(d["seq"] for d in peer.got if d["status"] == RUNNING)
        sent = _hostile_rounds(peer, zero, bad, rounds)
        peer.stream(zero)  # until the controller has run RUN_PERIODS periods, however slow the machine
        end = time.monotonic() + 60
        while time.monotonic() < end and max(d["seq"] for d in peer.got) < first + RUN_PERIODS:
            peer.listen()
        peer.stop_stream()
        stop = [peer.good(zero, status=STOPPED) for _ in range(3)]
        rc, out, err = _finish(ctrl, 60)
    finally:
        peer.close()
        if ctrl.poll() is None:
            ctrl.kill()
    return {"rc": rc, "out": out, "err": err, "stats": _stats(stats), "trace": read_timeseries(trace)} | {
        "sent": sent,
        "rounds": rounds,
        "stop": stop,
    }


def test_controller_bridge_survives_hostile_datagrams_and_ramps_on_the_real_stop(controller_run: dict) -> None:
    r = controller_run
    assert r["rc"] == 3, f"{r['out']}\n{r['err']}"
    s = r["stats"]
    assert s["status"] == "safe state"
    assert [e["event"] for e in s["safe_state_events"]] == ["ramp", "stopped"]
    assert "peer reported stopped" in s["safe_state_events"][0]["reason"]
    d = s["datagrams"]
    assert d["newest_peer_seq"] in r["stop"] and d["lost"] == 0 and d["resyncs"] == 0
    by_reason, by_field = _expected(malformed_kinds([0.0] * 6, 0), r["rounds"])
    assert d["malformed_by_reason"] == by_reason and d["malformed_header_fields"] == by_field
    assert d["foreign"] == r["sent"]["foreign"]
    assert d["out_of_window"] == r["sent"]["jumps"] + 1


def test_controller_bridge_applies_none_of_the_hostile_datagrams(controller_run: dict) -> None:
    cols, rows = controller_run["trace"]
    poses = rows[:, [c.startswith("recv.") for c in cols]]
    assert poses.shape[1] == 6 and len(rows) >= RUN_PERIODS
    assert np.all(poses == 0.0), "a hostile datagram's pose was applied"
    status = rows[:, cols.index("status")]
    ramp = np.nonzero(status >= 2)[0]
    assert ramp.size and ramp[0] >= RUN_PERIODS, "the forged first stop sent the controller to the ramp"


def test_a_flood_of_garbage_leaves_exact_counts_and_loses_no_valid_datagram(hil_fmus: Path, tmp_path: Path) -> None:
    """50 000 garbage datagrams in about 2 s, one valid datagram after every 20."""
    peer = _Peer()
    (pp,) = _free_ports(1)
    peer.dst = ("127.0.0.1", pp)
    stats = tmp_path / "plant.json"
    plant = _serve(
        hil_fmus / "StagePlant.fmu",
        pp,
        peer.port,
        *("--duration", "60", "--stats", str(stats), "--watchdog-periods", QUIET),
    )
    bias, bad = [50.0] * 6, [100.0] * 6
    n_garbage, every, chunk = 50_000, 20, 500
    kinds = malformed_kinds(bad, 0)
    expected_reason = dict.fromkeys(MALFORMED_REASONS, 0)
    expected_field = dict.fromkeys(HEADER_FIELDS, 0)
    foreign = jumps = 0
    try:
        peer.wait_for_bridge(plant)
        for _ in range(50):
            peer.good(bias)
            time.sleep(0.002)
        t0 = time.monotonic()
        for i in range(n_garbage):
            j = i % (len(kinds) + 2)
            if j < len(kinds):
                reason, field, data = kinds[j]
                peer.raw(data)
                expected_reason[reason] += 1
                if field is not None:
                    expected_field[field] += 1
            elif j == len(kinds):
                peer.foreign(encode(bad, seq=peer.seq))
                foreign += 1
            else:
                peer.raw(encode(bad, seq=peer.seq + 50_000 + i))
                jumps += 1
            if i % every == every - 1:
                peer.good(bias)
            if i % chunk == chunk - 1:  # paced: 2 s in all
                time.sleep(max(0.0, t0 + 2.0 * (i + 1) / n_garbage - time.monotonic()))
        n_good = peer.seq
        for _ in range(3):
            peer.good(bias, status=STOPPED)
        rc, out, err = _finish(plant, 60)
    finally:
        peer.close()
        if plant.poll() is None:
            plant.kill()
    assert rc == 0, f"{out}\n{err}"
    s = _stats(stats)
    d = s["datagrams"]
    if d["kernel_drops"]:
        pytest.skip(f"the kernel dropped {d['kernel_drops']} datagrams (the bridge was descheduled): counts not exact")
    assert s["status"] == "peer stopped"
    assert d["malformed_by_reason"] == expected_reason and d["malformed"] == sum(expected_reason.values())
    assert d["malformed_header_fields"] == expected_field
    assert d["foreign"] == foreign and d["out_of_window"] == jumps
    assert d["lost"] == 0 and n_good < d["received_unique"] <= n_good + 3 and d["newest_peer_seq"] >= n_good
    assert d["received"] - d["received_unique"] == jumps
    assert d["malformed"] + foreign + jumps == n_garbage


# --- a loop that raises -------------------------------------------------------------------

_RAISE_AT = 3000
_PATCH = f"""
import sys
from stage6dof.harness.hil import session as S
_step = S.Session._step
def _failing(self, fresh, newest, j):
    if j == {_RAISE_AT}:
        raise RuntimeError("injected failure in the loop")
    _step(self, fresh, newest, j)
S.Session._step = _failing
from stage6dof.harness.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _failing_bridge(fmu: Path, tmp: Path, *extra: str) -> tuple[int, str, str, dict, _Peer]:
    """A bridge whose loop raises at step ``_RAISE_AT`` (patched), fed by a crafted peer until it stops."""
    peer = _Peer()
    (port,) = _free_ports(1)
    peer.dst = ("127.0.0.1", port)
    cmd = [sys.executable, "-c", _PATCH, "hil", "serve", "--fmu", str(fmu), "--connect-timeout", "60"]
    cmd += ["--bind", f"127.0.0.1:{port}", "--peer", f"127.0.0.1:{peer.port}", "--stats", str(tmp / "stats.json")]
    cmd += ["--record", str(tmp / "trace.csv"), "--watchdog-periods", QUIET, "--hold-periods", QUIET, *extra]
    proc = _Proc(cmd)
    try:
        peer.wait_for_bridge(proc)
        peer.stream(([0.0] if "DMPC" in fmu.name else [50.0]) * 6)
        end = time.monotonic() + 90
        while time.monotonic() < end and not any(d["status"] == STOPPED for d in peer.got):
            peer.listen()
            if proc.poll() is not None:
                break
        rc, out, err = _finish(proc, 60)
        drained = time.monotonic() + 5  # the bridge may exit before the peer has read its last datagrams
        while time.monotonic() < drained and not any(d["status"] == STOPPED for d in peer.got):
            peer.listen()
    finally:
        peer.close()
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "error" in ln]
    assert len(lines) == 1 and "RuntimeError: injected failure in the loop" in lines[0], err
    assert any(d["status"] == STOPPED for d in peer.got), "the peer was told the bridge stopped"
    s = _stats(tmp / "stats.json")
    assert s["status"] == "error" and "injected failure" in s["reason"] and s["error"] == s["reason"]
    return rc, out, err, s, peer


def test_a_controller_loop_that_raises_ramps_to_the_bias_and_writes_status_error(fmu_dir: Path, tmp_path: Path) -> None:
    rc, out, err, s, _ = _failing_bridge(
        fmu_dir / "DMPC.fmu", tmp_path, "--scenario", "e5", "--duration", "30", "--start-after", "100"
    )
    assert rc == 2, f"{out}\n{err}"
    assert [e["event"] for e in s["safe_state_events"]] == ["ramp", "stopped"]
    assert "injected failure" in s["safe_state_events"][0]["reason"]
    cols, rows = read_timeseries(tmp_path / "trace.csv")
    status = rows[:, cols.index("status")]
    v = rows[:, [cols.index(f"send.V_{i}") for i in range(1, 7)]]
    assert np.all(status[:_RAISE_AT] == RUNNING) and np.all(status[_RAISE_AT:] >= 2)
    limits = s["bridge"]["safe_state"]
    bound, bias = np.array(limits["du_max_per_sample"]), limits["V_bias"]
    assert np.all(np.abs(np.diff(v[_RAISE_AT - 1 :], axis=0)) <= bound + 1e-9), "a ramp step exceeded Δu"
    assert np.all(v[-1] == bias) and status[-1] == STOPPED
    assert np.any(v[_RAISE_AT - 1] != bias), "the ramp started from the last output, not from the bias"


def test_a_plant_loop_that_raises_stops_and_writes_status_error(fmu_dir: Path, tmp_path: Path) -> None:
    rc, out, err, s, _ = _failing_bridge(fmu_dir / "StagePlant.fmu", tmp_path, "--duration", "30")
    assert rc == 2, f"{out}\n{err}"
    assert [e["event"] for e in s["safe_state_events"]] == ["stopped"]
    assert s["steps"] == _RAISE_AT and s["fmu_steps"] == _RAISE_AT and s["final_state"] == "stopped"


# --- the PID FMU ----------------------------------------------------------------------------


def test_the_pid_bridge_runs_with_limits_from_its_own_parameter_file(hil_fmus: Path, tmp_path: Path) -> None:
    peer = _Peer()
    (cp,) = _free_ports(1)
    peer.dst = ("127.0.0.1", cp)
    stats = tmp_path / "pid.json"
    ctrl = _serve(
        hil_fmus / "PID.fmu",
        cp,
        peer.port,
        *("--scenario", "e5", "--duration", "0.5", "--stats", str(stats)),
        *("--watchdog-periods", QUIET, "--hold-periods", QUIET, "--start-after", "100"),
    )
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end and not peer.got and ctrl.poll() is None:
            peer.listen()
        if ctrl.poll() is None:
            peer.stream([0.0] * 6)
        rc, out, err = _finish(ctrl, 90)
    finally:
        peer.close()
        if ctrl.poll() is None:
            ctrl.kill()
    assert rc == 0, f"{out}\n{err}"  # the bridge takes the PID's FMU state at start
    s = _stats(stats)
    assert s["status"] == "completed" and s["steps"] == 5000
    with zipfile.ZipFile(hil_fmus / "PID.fmu") as z:
        own = parse_parameters(tomllib.loads(z.read("resources/stage6dof.toml").decode()))
    limits = s["bridge"]["safe_state"]
    assert limits["du_max_per_sample"] == [own.value("du_max_in")] * 3 + [own.value("du_max_out")] * 3
    assert "resources/stage6dof.toml" in limits["du_source"] and limits["V_bias"] == own.actuator.V_bias
    assert s["tracking"]["axes"] is not None


# --- command-line refusals --------------------------------------------------------------------


def _refused(capsys: pytest.CaptureFixture, *args: str) -> str:
    rc = cli_main(["hil", "serve", *args])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--step", "1e-9"), ("--step 1e-09", "1e-06")),
        (("--step", "inf"), ("--step inf",)),
        (("--duration", "inf"), ("--duration inf", "finite")),
        (("--duration", "nan"), ("--duration nan",)),
        (("--connect-timeout", "1e400"), ("--connect-timeout inf",)),
    ],
)
def test_bad_numbers_on_the_command_line_are_refused(capsys, fmu_dir: Path, args: tuple, words: tuple) -> None:
    err = _refused(capsys, "--fmu", str(fmu_dir / "StagePlant.fmu"), *args)
    for w in words:
        assert w in err, err


def test_a_file_that_is_not_an_fmu_is_refused(capsys, tmp_path: Path) -> None:
    empty = tmp_path / "empty.fmu"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("resources/readme.txt", "no model description")
    assert "modelDescription.xml" in _refused(capsys, "--fmu", str(empty))
    text = tmp_path / "text.fmu"
    text.write_text("not a zip")
    assert "not a readable FMU" in _refused(capsys, "--fmu", str(text))


@pytest.mark.parametrize(
    ("toml", "words"),
    [
        ('recieve = ["V_1"]\n', ("unknown key 'recieve'", "did you mean 'receive'")),
        ('receive = ["V_1"]\nsignals = []\n', ("unknown key 'signals'",)),
        ('receive = "V_1"\n', ("'receive' must be a list", "str")),
        ('receive = ["V_1", 2]\n', ("item 2 is int",)),
        ("receive = { V_1 = 1 }\n", ("'receive' must be a list", "dict")),
        ('send = ["x_mes"]\n', ("'x_mes'", "did you mean 'x_meas'")),
        ('receive = ["V_1", "V_1"]\n', ("more than once",)),
        ("receive = [\n", ("not valid TOML",)),
    ],
)
def test_bad_signal_files_are_refused_in_one_line(capsys, fmu_dir: Path, tmp_path: Path, toml: str, words) -> None:
    f = tmp_path / "signals.toml"
    f.write_text(toml)
    err = _refused(capsys, "--fmu", str(fmu_dir / "StagePlant.fmu"), "--signals", str(f))
    assert str(f) in err
    for w in words:
        assert w in err, err
