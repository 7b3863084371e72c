"""The UDP side of the HIL bridge: socket, receive bookkeeping (INTERFACES.md §7).

:class:`Link` owns one non-blocking UDP socket bound to ``--bind`` and sends to
``--peer``. :meth:`Link.poll` drains every datagram waiting and classifies each by its
sequence number (§7 index 2):

- malformed (short, wrong magic/version/count, wrong length, bad header, NaN/inf
  value): counted per reason and dropped, never applied;
- newer than any before: becomes *the newest valid datagram*, which the bridge applies
  at its next step (the older ones it superseded are never applied);
- a sequence number seen before: duplicate; older than the newest and not seen:
  out-of-order (counted, not applied);
- late: a datagram read after the start of the period it was due for (its sender
  time mapped onto our clock, :class:`~harness.hil.pacing.PhaseAligner`) — includes
  our own overruns, which read the socket late;
- lost: sequence numbers between the first and the newest never received.

The peer's FIRST datagram is checked for version and count (:meth:`Codec.first_check`):
a mismatch raises :class:`~harness.hil.datagram.ProtocolMismatchError` (the bridge stops).
"""

from __future__ import annotations

import socket

from ..errors import HarnessError
from .datagram import MALFORMED_REASONS, Codec
from .pacing import PhaseAligner, Schedule

__all__ = ["Link", "parse_address"]

SEEN_WINDOW = 4096
RCVBUF_BYTES = 4 << 20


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

    def __init__(self, bind: tuple[str, int], peer: tuple[str, int], codec: Codec, schedule: Schedule) -> None:
        self.codec = codec
        self.schedule = schedule
        self.peer = peer
        self.peer_text = f"{peer[0]}:{peer[1]}"
        try:
            family = socket.AF_INET6 if ":" in bind[0] else socket.AF_INET
            self.sock = socket.socket(family, socket.SOCK_DGRAM)
            try:  # past rmem_max when allowed (root): a stall of tens of ms must not overflow the queue
                self.sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), RCVBUF_BYTES)
            except OSError:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            self.sock.bind(bind)
        except OSError as exc:
            raise HarnessError(f"--bind {bind[0]}:{bind[1]}: cannot bind a UDP socket: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)
        try:
            self._peer_addr = socket.getaddrinfo(peer[0], peer[1], self.sock.family, socket.SOCK_DGRAM)[0][4]
        except OSError as exc:
            self.sock.close()
            raise HarnessError(f"--peer {self.peer_text}: cannot resolve: {exc}") from exc
        self.bound = self.sock.getsockname()[:2]
        self._rx = bytearray(65536)
        self._rxv = memoryview(self._rx)
        self.aligner = PhaseAligner(schedule.period_ns)
        self.align_blocks_done = 0
        # receive state
        self.linked = False
        self.newest: tuple | None = None  # fields of the newest valid datagram
        self.newest_seq = -1
        self.fresh = 0  # count of datagrams that became the newest (the watchdog's pulse)
        self.first_seq: int | None = None
        self.received = 0  # valid datagrams, any kind
        self.unique = 0
        self.duplicate = self.out_of_order = self.late = 0
        self.malformed = dict.fromkeys(MALFORMED_REASONS, 0)
        self.send_errors = 0
        self.sent = 0
        self._seen = [-1] * SEEN_WINDOW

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
        recv = self.sock.recv_into
        view = self._rxv
        while True:
            try:
                n = recv(view)
            except BlockingIOError:
                return got
            except OSError:  # ICMP port unreachable reported on the socket: the peer is not there (yet)
                continue
            got += self._take(n, now_ns, timed)

    def _take(self, n: int, now_ns: int, timed: bool) -> int:
        codec = self.codec
        if not self.linked:
            codec.first_check(self._rx, n, self.peer_text)
        reason, f = codec.check(self._rx, n)
        if reason is not None:
            self.malformed[reason] += 1
            return 0
        seq = int(f[2])
        self.received += 1
        aligner = self.aligner
        sent_ns = int(f[4] * 1e9)
        if timed and aligner.add(now_ns - sent_ns):
            self.align_blocks_done += 1
        theta = aligner.theta_ns if aligner.theta_ns is not None else now_ns - sent_ns
        sch = self.schedule
        # due at the start of the period after the one it was sent in (on our clock)
        p = sch.period_ns
        due = sch.epoch_ns + ((sent_ns + theta - sch.epoch_ns) // p + 1) * p
        if not self.linked:
            self.linked = True
            self.first_seq = seq
        seen = self._seen
        slot = seq % SEEN_WINDOW
        if seq > self.newest_seq:
            self.newest_seq = seq
            self.newest = f
            self.fresh += 1
            seen[slot] = seq
            self.unique += 1
            if now_ns > due:
                self.late += 1
            return 1
        if seen[slot] == seq:
            self.duplicate += 1
        else:
            seen[slot] = seq
            self.unique += 1
            self.out_of_order += 1
        return 0

    def discard_backlog(self) -> int:
        """Read and drop what queued before the loop started (checking the first datagram, §7)."""
        n_dropped = 0
        while True:
            try:
                n = self.sock.recv_into(self._rxv)
            except BlockingIOError:
                return n_dropped
            except OSError:
                continue
            if not self.linked:
                self.codec.first_check(self._rx, n, self.peer_text)
            n_dropped += 1

    @property
    def lost(self) -> int:
        if self.first_seq is None:
            return 0
        return max(0, self.newest_seq - self.first_seq + 1 - self.unique)

    def counts(self) -> dict:
        return {
            "sent": self.sent,
            "send_errors": self.send_errors,
            "received": self.received,
            "received_unique": self.unique,
            "lost": self.lost,
            "late": self.late,
            "duplicate": self.duplicate,
            "out_of_order": self.out_of_order,
            "malformed": sum(self.malformed.values()),
            "malformed_by_reason": dict(self.malformed),
            "first_peer_seq": self.first_seq,
            "newest_peer_seq": self.newest_seq if self.newest_seq >= 0 else None,
        }

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
