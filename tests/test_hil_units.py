"""HIL bridge pieces without pacing: datagram (docs/interfaces.md §7), link counters, injector, watchdog, signals."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest

from stage6dof.harness.errors import HarnessError
from stage6dof.harness.hil.datagram import (
    MAGIC,
    RUNNING,
    STOPPED,
    VERSION,
    Codec,
    ProtocolMismatchError,
    decode,
    encode,
)
from stage6dof.harness.hil.inject import Injector, InjectSpec, parse_inject
from stage6dof.harness.hil.link import Link, parse_address
from stage6dof.harness.hil.pacing import PhaseAligner, Schedule
from stage6dof.harness.hil.signals import CONTROLLER, PLANT, default_signals
from stage6dof.harness.hil.watchdog import HOLDING, RAMPING, Ramp, Watchdog

# --- datagram ------------------------------------------------------------------------------


def test_datagram_layout_is_little_endian_doubles() -> None:
    c = Codec(2, 2)
    raw = bytes(c.pack(5, 3, 1.25, RUNNING, [1.5, -2.0]))
    assert raw == struct.pack("<9d", MAGIC, VERSION, 5, 3, 1.25, 0, 2, 1.5, -2.0)
    assert decode(raw)["values"] == [1.5, -2.0]
    reason, f = c.check(raw, len(raw))
    assert reason is None and f[7:] == (1.5, -2.0) and f[2] == 5


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (encode([1.0, 2.0])[:40], "short"),
        (encode([1.0, 2.0])[:-8], "short"),
        (encode([1.0, 2.0], magic=1.0), "magic"),
        (encode([1.0, 2.0], version=2), "version"),
        (encode([1.0, 2.0, 3.0]), "count"),
        (encode([1.0, math.nan]), "nan"),
        (encode([1.0, math.inf]), "nan"),
        (encode([1.0, 2.0], seq=1.5), "header"),
        (encode([1.0, 2.0], status=7), "header"),
    ],
)
def test_malformed_datagrams_are_named(data: bytes, reason: str) -> None:
    c = Codec(2, 2)
    got, fields = c.check(data, len(data))
    assert got == reason
    assert fields == ()


def test_extra_bytes_after_a_good_header_are_refused() -> None:
    c = Codec(2, 2)
    data = encode([1.0, 2.0]) + b"\0" * 8
    assert c.check(data, len(data))[0] == "length"


def test_first_datagram_mismatch_names_both_versions_and_counts() -> None:
    c = Codec(6, 6)
    bad = encode([0.0] * 6, version=2)
    with pytest.raises(ProtocolMismatchError, match=r"version 2.*version 1"):
        c.first_check(bad, len(bad), "127.0.0.1:9")
    bad = encode([0.0] * 5)
    with pytest.raises(ProtocolMismatchError, match=r"sends 5 values.*receives 6"):
        c.first_check(bad, len(bad), "127.0.0.1:9")
    junk = b"hello world, not ours"  # no magic: dropped as malformed, not a mismatch
    c.first_check(junk, len(junk), "127.0.0.1:9")


# --- link -------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _drain(link: Link, expect: int, timeout: float = 2.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.poll(time.perf_counter_ns())
        total = link.received + sum(link.malformed.values())
        if total >= expect:
            return
    raise AssertionError(f"only {link.received} datagrams arrived, expected {expect}")


def test_link_counts_lost_duplicate_out_of_order_and_malformed() -> None:
    sch = Schedule(1e-4)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    # synchronised by its first two datagrams (resync_after=2): the counts of one in-window stretch
    link = Link(("127.0.0.1", 0), tx.getsockname(), Codec(2, 2), sch, resync_after=2)
    try:
        dst = link.bound
        seqs = [0, 1, 2, 4, 3, 3, 6, 7, 9]  # 5 and 8 lost; 3 out of order, then duplicate
        for s in seqs:
            tx.sendto(encode([float(s), 0.0], seq=s), dst)
        for bad in (encode([1.0, 2.0], magic=0.0), encode([1.0, math.nan], seq=10), encode([1.0]), b"xx"):
            tx.sendto(bad, dst)
        _drain(link, len(seqs) + 4)
        assert link.newest_seq == 9 and link.newest[7] == 9.0  # the newest, never a malformed one
        assert link.duplicate == 1 and link.out_of_order == 1 and link.lost == 2
        assert link.malformed == {"short": 1, "magic": 1, "version": 0, "count": 1, "length": 0, "header": 0, "nan": 1}
        assert link.fresh == 6  # 0 and 1 synchronise the link together (one fresh), then 2, 4, 6, 7, 9
    finally:
        tx.close()
        link.close()


def test_link_first_datagram_with_wrong_version_raises() -> None:
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    link = Link(("127.0.0.1", 0), tx.getsockname(), Codec(2, 2), Schedule(1e-4))
    try:
        tx.sendto(encode([1.0, 2.0], version=3), link.bound)
        with pytest.raises(ProtocolMismatchError, match="version 3"):
            _drain(link, 1)
    finally:
        tx.close()
        link.close()


def test_parse_address() -> None:
    assert parse_address("127.0.0.1:5000", "--bind") == ("127.0.0.1", 5000)
    assert parse_address(":5000", "--bind") == ("127.0.0.1", 5000)
    with pytest.raises(HarnessError, match="HOST:PORT"):
        parse_address("5000", "--peer")
    with pytest.raises(HarnessError, match="70000"):
        parse_address("h:70000", "--peer")


# --- injector ---------------------------------------------------------------------------


def test_parse_inject() -> None:
    s = parse_inject("drop=0.1,reorder=0.02,duplicate=0.02,spike=2x0.01")
    assert (s.drop, s.reorder, s.duplicate, s.spike_periods, s.spike_rate) == (0.1, 0.02, 0.02, 2, 0.01)
    assert not parse_inject(None).active
    for bad, msg in (
        ("drop=2", "between 0 and 1"),
        ("jam=0.1", "unknown fault"),
        ("spike=0.1", "NxRATE"),
        ("drop", "KEY=VALUE"),
        ("drop=x", "not a number"),
    ):
        with pytest.raises(HarnessError, match=msg):
            parse_inject(bad)


def test_injector_counts_match_what_a_receiver_sees() -> None:
    out: list[bytes] = []
    inj = Injector(InjectSpec(0.1, 0.05, 0.05, 3, 0.02), out.append, seed=7)
    n = 20000
    for k in range(n):
        inj.send(encode([float(k)], seq=k), k)
    inj.flush()
    seqs = [int(decode(b)["seq"]) for b in out]
    seen: set[int] = set()
    newest, dup, ooo = -1, 0, 0
    for s in seqs:
        if s in seen:
            dup += 1
        elif s < newest:
            ooo += 1
        newest = max(newest, s)
        seen.add(s)
    assert n - len(seen) == inj.dropped
    assert dup == inj.duplicated
    assert ooo == inj.reordered
    assert inj.spikes > 0 and inj.delayed > 0
    # seeded: the same faults again
    out2: list[bytes] = []
    inj2 = Injector(InjectSpec(0.1, 0.05, 0.05, 3, 0.02), out2.append, seed=7)
    for k in range(n):
        inj2.send(encode([float(k)], seq=k), k)
    inj2.flush()
    assert out2 == out


# --- pacing -----------------------------------------------------------------------------


def test_phase_aligner_finds_the_peer_epoch() -> None:
    a = PhaseAligner(100_000, first_block=8, block=8)
    epoch = 1_000_000
    peer_epoch = 1_037_000  # 37 µs later
    for i in range(8):
        done = a.add(peer_epoch + 4000 + (i % 3) * 1000)  # shortest delivery 4 µs
    assert done
    assert a.correction(epoch) == 41_000


# --- watchdog ---------------------------------------------------------------------------


def test_controller_watchdog_holds_recovers_then_ramps_and_stops() -> None:
    h, T = 1e-4, 100_000
    ramp = Ramp([0, 1], 50.0, [3.7, 1.7])
    wd = Watchdog(CONTROLLER, 10, 5, ramp, h)
    t = 0
    assert wd.tick(0, True, False, t) == 0
    for k in range(1, 10):
        assert wd.tick(k, False, False, k * T) == 0
    assert wd.tick(10, False, False, 10 * T) == HOLDING
    assert wd.tick(11, True, False, 11 * T) == 0  # recovery during the hold
    assert [e["event"] for e in wd.events] == ["hold", "recovered"]
    k = 12
    while wd.state != RAMPING:
        wd.tick(k, False, False, k * T)
        k += 1
    assert 11 + 10 + 5 <= k - 1 <= 11 + 10 + 5 + 1
    buf = [60.0, 40.0]
    trace = [list(buf)]
    while not wd.finished:
        wd.tick(k, False, False, k * T)
        wd.advance_ramp(k, buf)
        trace.append(list(buf))
        k += 1
    assert buf == [50.0, 50.0]
    for a, b in zip(trace, trace[1:], strict=False):
        assert abs(b[0] - a[0]) <= 3.7 + 1e-12 and abs(b[1] - a[1]) <= 1.7 + 1e-12
    assert [e["event"] for e in wd.events] == ["hold", "recovered", "hold", "ramp", "stopped"]


def test_peer_stopped_sends_the_controller_to_the_ramp() -> None:
    wd = Watchdog(CONTROLLER, 10, 5, Ramp([0], 50.0, [1.0]), 1e-4)
    assert wd.tick(0, True, True, 0) == RAMPING
    assert "peer reported stopped" in wd.events[0]["reason"]


def test_plant_watchdog_holds_and_stops() -> None:
    wd = Watchdog(PLANT, 3, 2, None, 1e-4)
    states = [wd.tick(k, k == 0, False, k * 100_000) for k in range(8)]
    assert states[:3] == [0, 0, 0] and states[3] == HOLDING and STOPPED in states and wd.finished


def test_default_signal_lists() -> None:
    c, p = default_signals(CONTROLLER), default_signals(PLANT)
    assert c.receive == p.send == ("x_meas", "y_meas", "alpha_meas", "theta_x_meas", "theta_y_meas", "z_meas")
    assert c.send == p.receive == tuple(f"V_{i}" for i in range(1, 7))


def test_pose_times_score_each_plant_sample_at_its_own_time():
    from stage6dof.harness.hil.stats import pose_times

    h = 1e-4
    # the usual case: period j holds the plant's datagram 100 + j (offset 100) ...
    seq = np.arange(20) + 100
    # ... then a 5-period stall of the link: the same datagram held, then the backlog's newest
    seq[10:15] = seq[9]
    running = np.ones(20, dtype=bool)
    t = pose_times(seq, running, h)
    np.testing.assert_allclose(t[:10], np.arange(10) * h)
    assert np.isnan(t[10:15]).all()  # a held datagram is not scored again
    np.testing.assert_allclose(t[15:], np.arange(15, 20) * h)
    running[3] = False
    assert np.isnan(pose_times(seq, running, h)[3])
