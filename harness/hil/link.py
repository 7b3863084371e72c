"""The UDP side of the HIL bridge: socket, receive bookkeeping (docs/interfaces.md §7).

:class:`Link` owns one non-blocking UDP socket bound to ``--bind`` and sends to
``--peer``. :meth:`Link.poll` drains every datagram waiting and classifies each:

- from an address other than ``--peer`` (host and port): counted (``foreign``, with the
  first few source addresses) and dropped, before anything else is looked at;
- malformed (short, wrong magic/version/count, wrong length, a header field out of its
  range, NaN/inf value; :meth:`Codec.check`): counted per reason and dropped, never applied;
- otherwise by its sequence number (§7 index 2, :class:`~harness.hil.sequence.SequenceTracker`):
  the newest within the window becomes *the newest valid datagram*, which the bridge
  applies at its next step (older ones it superseded are never applied); duplicates,
  out-of-order and out-of-window datagrams are counted, not applied; the link
  synchronises (at the start, and again for a restarted peer) on a run of consecutive
  in-order datagrams;
- late: a datagram that became the newest after the start of the period it was due for
  (its sender time mapped onto our clock, :class:`~harness.hil.pacing.PhaseAligner`) —
  includes our own overruns, which read the socket late;
- lost: sequence numbers between the first and the newest never received.

Only datagrams that become the newest feed the phase estimate, so a datagram outside the
window cannot move our schedule. The peer's FIRST valid-looking datagram is checked for
version and count (:meth:`Codec.first_check`): a mismatch raises
:class:`~harness.hil.datagram.ProtocolMismatchError` (the bridge stops).
"""

from __future__ import annotations

import os
import socket

from ..errors import HarnessError
from .datagram import MALFORMED_REASONS, Codec
from .pacing import PhaseAligner, Schedule
from .sequence import NEWEST, RESYNC_AFTER, SEQ_WINDOW, SequenceTracker

__all__ = ["Link", "parse_address"]

RCVBUF_BYTES = 4 << 20
FOREIGN_SOURCES = 8  # distinct foreign source addresses kept for the statistics


def parse_address(text: str, option: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, host defaulting to 127.0.0.1) → (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        raise HarnessError(f"{option} {text!r} is not HOST:PORT (e.g. 127.0.0.1:50001)")
    host = host.strip("[]") or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise HarnessError(f"{option} {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise HarnessError(f"{option} {text!r}: port {p} is outside 0 … 65535")
    return host, p


class Link:
    """One UDP socket to one peer, with the receive counters of §7."""

    def __init__(
        self,
        bind: tuple[str, int],
        peer: tuple[str, int],
        codec: Codec,
        schedule: Schedule,
        *,
        window: int = SEQ_WINDOW,
        resync_after: int = RESYNC_AFTER,
    ) -> None:
        self.codec = codec
        self.schedule = schedule
        self.peer = peer
        self.peer_text = f"{peer[0]}:{peer[1]}"
        self.sock = _open_socket(bind)
        try:
            self._peer_addr = socket.getaddrinfo(peer[0], peer[1], self.sock.family, socket.SOCK_DGRAM)[0][4]
        except OSError as exc:
            self.sock.close()
            raise HarnessError(f"--peer {self.peer_text}: cannot resolve: {exc}") from exc
        self._peer_host, self._peer_port = self._peer_addr[0], self._peer_addr[1]
        self.bound = self.sock.getsockname()[:2]
        self._rx = bytearray(65536)
        self._rxv = memoryview(self._rx)
        self.aligner = PhaseAligner(schedule.period_ns)
        self.align_blocks_done = 0
        self.seq = SequenceTracker(window, resync_after)
        self._resyncs = 0
        # receive state
        self.linked = False  # a datagram from the peer passed the first-datagram check
        self.newest: tuple | None = None  # fields of the newest valid datagram
        self.fresh = 0  # count of datagrams that became the newest (the watchdog's pulse)
        self.received = 0  # valid datagrams from the peer, any kind
        self.late = 0
        self.malformed = dict.fromkeys(MALFORMED_REASONS, 0)
        self.foreign = 0
        self.foreign_sources: list[str] = []
        self.send_errors = 0
        self.sent = 0

    @property
    def newest_seq(self) -> int:
        """The newest accepted sequence number of the peer (−1 before the link synchronised)."""
        return self.seq.newest

    # --- send -------------------------------------------------------------------------
    def send(self, data: bytes | memoryview) -> None:
        try:
            self.sock.sendto(data, self._peer_addr)
            self.sent += 1
        except OSError:  # ECONNREFUSED from an earlier ICMP, ENOBUFS: a lost datagram, not a crash
            self.send_errors += 1

    # --- receive ----------------------------------------------------------------------
    def poll(self, now_ns: int, timed: bool = True) -> int:
        """Drain the socket (non-blocking); returns how many datagrams became the newest.

        ``timed``: ``now_ns`` is the datagrams' arrival time to within the spin's µs (we
        were spinning); only then do they feed the phase estimate.
        """
        got = 0
        recv = self.sock.recvfrom_into
        view = self._rxv
        host, port = self._peer_host, self._peer_port
        while True:
            try:
                n, addr = recv(view)
            except BlockingIOError:
                return got
            except OSError:  # ICMP port unreachable reported on the socket: the peer is not there (yet)
                continue
            if addr[1] != port or addr[0] != host:
                self._foreign(addr)
                continue
            got += self._take(n, now_ns, timed)

    def _foreign(self, addr: tuple) -> None:
        self.foreign += 1
        if len(self.foreign_sources) < FOREIGN_SOURCES:
            text = f"{addr[0]}:{addr[1]}"
            if text not in self.foreign_sources:
                self.foreign_sources.append(text)

    def _take(self, n: int, now_ns: int, timed: bool) -> int:
        codec = self.codec
        if not self.linked:
            codec.first_check(self._rx, n, self.peer_text)
        reason, f = codec.check(self._rx, n)
        if reason is not None:
            self.malformed[reason] += 1
            return 0
        self.linked = True
        self.received += 1
        sq = self.seq
        if sq.take(int(f[2])) != NEWEST:
            return 0
        self.newest = f
        self.fresh += 1
        if sq.resyncs != self._resyncs:  # a restarted peer: its clock restarted too
            self._resyncs = sq.resyncs
            self._restart_aligner()
        aligner = self.aligner
        sent_ns = int(f[4] * 1e9)  # < 2^53 s: checked by the codec
        if timed and aligner.add(now_ns - sent_ns):
            self.align_blocks_done += 1
        theta = aligner.theta_ns if aligner.theta_ns is not None else now_ns - sent_ns
        sch = self.schedule
        # due at the start of the period after the one it was sent in (on our clock)
        p = sch.period_ns
        due = sch.epoch_ns + ((sent_ns + theta - sch.epoch_ns) // p + 1) * p
        if now_ns > due:
            self.late += 1
        return 1

    def _restart_aligner(self) -> None:
        """A fresh phase estimate (its first block aligns in full), keeping the corrections made so far."""
        old = self.aligner
        self.aligner = PhaseAligner(self.schedule.period_ns)
        self.aligner.corrections = old.corrections

    def discard_backlog(self) -> int:
        """Read and drop what queued before the loop started (checking the peer's first datagram, §7)."""
        n_dropped = 0
        host, port = self._peer_host, self._peer_port
        while True:
            try:
                n, addr = self.sock.recvfrom_into(self._rxv)
            except BlockingIOError:
                return n_dropped
            except OSError:
                continue
            if addr[1] != port or addr[0] != host:
                self._foreign(addr)
                continue
            if not self.linked:
                self.codec.first_check(self._rx, n, self.peer_text)
            n_dropped += 1

    @property
    def lost(self) -> int:
        return self.seq.lost

    @property
    def unique(self) -> int:
        return self.seq.unique

    @property
    def duplicate(self) -> int:
        return self.seq.duplicate

    @property
    def out_of_order(self) -> int:
        return self.seq.out_of_order

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped on our socket (receive queue full), from /proc/net/udp*; None elsewhere."""
        try:
            inode = os.fstat(self.sock.fileno()).st_ino
        except OSError:
            return None
        for table in ("/proc/net/udp", "/proc/net/udp6"):
            try:
                with open(table, encoding="ascii") as f:
                    for line in f.readlines()[1:]:
                        cols = line.split()
                        if len(cols) >= 13 and cols[9] == str(inode):
                            return int(cols[12])
            except (OSError, ValueError):
                continue
        return None

    def counts(self) -> dict:
        sq = self.seq
        return {
            "sent": self.sent,
            "send_errors": self.send_errors,
            "received": self.received,
            "received_unique": sq.unique,
            "lost": sq.lost,
            "late": self.late,
            "duplicate": sq.duplicate,
            "out_of_order": sq.out_of_order,
            "out_of_window": sq.out_of_window,
            "resyncs": sq.resyncs,
            "synchronised": sq.synced,
            "malformed": sum(self.malformed.values()),
            "malformed_by_reason": dict(self.malformed),
            "malformed_header_fields": dict(self.codec.header_fields),
            "foreign": self.foreign,
            "foreign_sources": list(self.foreign_sources),
            "kernel_drops": self.kernel_drops(),
            "first_peer_seq": sq.first_ever,
            "newest_peer_seq": sq.newest if sq.newest >= 0 else None,
        }

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def _open_socket(bind: tuple[str, int]) -> socket.socket:
    """A non-blocking UDP socket bound to ``bind``, its receive queue enlarged (a stall must not overflow it)."""
    try:
        family = socket.AF_INET6 if ":" in bind[0] else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
    except OSError as exc:
        raise HarnessError(f"--bind {bind[0]}:{bind[1]}: cannot open a UDP socket: {exc.strerror or exc}") from exc
    try:
        try:  # past rmem_max when allowed (root): a stall of tens of ms must not overflow the queue
            sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), RCVBUF_BYTES)
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        sock.bind(bind)
    except OSError as exc:
        sock.close()
        raise HarnessError(f"--bind {bind[0]}:{bind[1]}: cannot bind a UDP socket: {exc.strerror or exc}") from exc
    sock.setblocking(False)
    return sock
