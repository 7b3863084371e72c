"""The HIL datagram of docs/interfaces.md §7: one vector of little-endian float64.

| index | field |
|---|---|
| 0 | magic 6000001.0 |
| 1 | protocol version (1) |
| 2 | sequence number of this datagram (0, 1, 2, …) |
| 3 | newest sequence number received from the peer (echo; −1 before any) |
| 4 | sender time, s, on the sender's monotonic clock from its start |
| 5 | status (0 running, 1 holding, 2 ramping to safe state, 3 stopped) |
| 6 | value count n |
| 7 … 7+n−1 | the values, in signal-list order |

:class:`Codec` packs into one preallocated buffer and checks a received datagram
without allocating more than the tuple ``struct`` returns. A datagram is *malformed*
for one of :data:`MALFORMED_REASONS`; the peer's *first* datagram with a wrong version or
count is not malformed but a :class:`ProtocolMismatchError` (the bridge stops, §7).

Header fields are validated like the values (§7): sequence number and echo finite,
integral, ≥ 0 (echo ≥ −1) and below 2^53 (:data:`COUNTER_LIMIT`, the largest range in
which a float64 holds every integer); sender time finite, ≥ 0 and below 2^53 s (so that
its nanoseconds are a plain integer); status one of the four codes; count integral and
equal to the receive list's length. A bad header field is reason ``header``, and
:attr:`Codec.header_fields` says which field (``seq``, ``echo``, ``time``, ``status``).
Nothing here raises on any input: every comparison is on floats, an integer conversion
only happens after the range check.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from ..errors import HarnessError

__all__ = [
    "MAGIC",
    "VERSION",
    "HEADER",
    "RUNNING",
    "HOLDING",
    "RAMPING",
    "STOPPED",
    "STATUS_NAMES",
    "MALFORMED_REASONS",
    "HEADER_FIELDS",
    "COUNTER_LIMIT",
    "TIME_LIMIT_S",
    "ProtocolMismatchError",
    "Codec",
    "encode",
]

MAGIC = 6000001.0
VERSION = 1
HEADER = 7  # doubles before the values
RUNNING, HOLDING, RAMPING, STOPPED = 0, 1, 2, 3
STATUS_NAMES = {RUNNING: "running", HOLDING: "holding", RAMPING: "ramping to safe state", STOPPED: "stopped"}
# short: fewer bytes than the header or than the declared count needs (or not a multiple of 8);
# length: more bytes than the declared count; header: seq/echo/time/status out of their ranges
# (HEADER_FIELDS says which); nan: a value that is NaN or ±inf.
MALFORMED_REASONS = ("short", "magic", "version", "count", "length", "header", "nan")
HEADER_FIELDS = ("seq", "echo", "time", "status")
COUNTER_LIMIT = float(2**53)  # sequence numbers and echo: integral, 0 (−1 echo) … 2^53 − 1
TIME_LIMIT_S = float(2**53)  # sender time, s: 0 … below 2^53

_HEAD = struct.Struct(f"<{HEADER}d")


class ProtocolMismatchError(HarnessError):
    """The peer's first datagram speaks another protocol version or value count (§7)."""


class Codec:
    """Packs our datagrams (``n_send`` values) and checks the peer's (``n_recv`` values)."""

    def __init__(self, n_send: int, n_recv: int) -> None:
        self.n_send, self.n_recv = int(n_send), int(n_recv)
        self._out = struct.Struct(f"<{HEADER + self.n_send}d")
        self._in = struct.Struct(f"<{HEADER + self.n_recv}d")
        self.out_size = self._out.size
        self.in_size = self._in.size
        self.out_buf = bytearray(self.out_size)
        self.out_view = memoryview(self.out_buf)
        self.header_fields = dict.fromkeys(HEADER_FIELDS, 0)  # reason "header", by field

    def pack(self, seq: int, echo: int, time_s: float, status: int, values: Sequence[float]) -> memoryview:
        """Our datagram in the preallocated buffer (valid until the next call)."""
        self._out.pack_into(self.out_buf, 0, MAGIC, VERSION, seq, echo, time_s, status, self.n_send, *values)
        return self.out_view

    def check(self, buf: bytes | bytearray | memoryview, nbytes: int) -> tuple[str | None, tuple]:
        """(None, fields) for a good datagram, else (reason, ()) with a :data:`MALFORMED_REASONS` entry.

        ``fields`` is the whole unpacked tuple: header at 0 … 6, the values from 7. For
        reason ``header`` the bad field is counted in :attr:`header_fields`.
        """
        if nbytes < _HEAD.size or nbytes % 8:
            return "short", ()
        head = _HEAD.unpack_from(buf, 0)
        if head[0] != MAGIC:
            return "magic", ()
        if head[1] != VERSION:
            return "version", ()
        if head[6] != self.n_recv:
            return "count", ()
        if nbytes != self.in_size:
            return ("short" if nbytes < self.in_size else "length"), ()
        bad = _bad_header_field(head)
        if bad is not None:
            self.header_fields[bad] += 1
            return "header", ()
        fields = self._in.unpack_from(buf, 0)
        isfinite = math.isfinite
        for i in range(HEADER, HEADER + self.n_recv):
            if not isfinite(fields[i]):
                return "nan", ()
        return None, fields

    def first_check(self, buf: bytes | bytearray | memoryview, nbytes: int, peer: str) -> None:
        """Raise :class:`ProtocolMismatchError` if the peer's first datagram has a wrong version or count.

        Only a datagram that *is* a §7 datagram of another kind counts: our magic, and an
        integral version other than ours, or an integral count other than ours that its
        length agrees with. Anything else (NaN, ±inf, fractions, a length that contradicts
        the count) is merely malformed: counted and dropped by :meth:`check`.
        """
        if nbytes < _HEAD.size:
            return
        head = _HEAD.unpack_from(buf, 0)
        if head[0] != MAGIC:
            return
        if head[1] != VERSION:
            if not _counter(head[1], 0.0):
                return
            raise ProtocolMismatchError(
                f"peer {peer} speaks HIL protocol version {_num(head[1])}, this bridge speaks version {VERSION} "
                "(docs/interfaces.md §7); stopping"
            )
        n = head[6]
        if n != self.n_recv and _counter(n, 0.0) and nbytes == 8 * (HEADER + int(n)):
            raise ProtocolMismatchError(
                f"peer {peer} sends {_num(n)} values per datagram, this bridge receives {self.n_recv} "
                "(its receive signal list); the two signal lists disagree; stopping"
            )


def _counter(x: float, low: float) -> bool:
    """``x`` is an integral float in ``low`` … 2^53 − 1 (NaN and ±inf fail the range test)."""
    return low <= x < COUNTER_LIMIT and x == math.floor(x)


def _bad_header_field(head: tuple) -> str | None:
    """The first of seq, echo, time, status (§7 indices 2-5) outside its range, or None."""
    if not _counter(head[2], 0.0):
        return "seq"
    if not _counter(head[3], -1.0):
        return "echo"
    if not 0.0 <= head[4] < TIME_LIMIT_S:
        return "time"
    if head[5] not in STATUS_NAMES:  # 0.0 … 3.0 hash like 0 … 3; NaN, inf, 0.5 are not keys
        return "status"
    return None


def _num(x: float) -> str:
    return str(int(x)) if abs(x) < COUNTER_LIMIT and x == math.floor(x) else repr(x)


def encode(
    values: Sequence[float],
    seq: int = 0,
    echo: int = -1,
    time_s: float = 0.0,
    status: int = RUNNING,
    *,
    magic: float = MAGIC,
    version: float = VERSION,
    count: float | None = None,
) -> bytes:
    """One datagram as bytes (tests and test peers; any field may be made wrong on purpose)."""
    n = len(values) if count is None else count
    return struct.pack(f"<{HEADER + len(values)}d", magic, version, seq, echo, time_s, status, n, *values)


def decode(data: bytes) -> dict:
    """A datagram's fields by name (for tests and diagnostics; no validation beyond the length)."""
    if len(data) < _HEAD.size or len(data) % 8:
        raise ValueError(f"datagram of {len(data)} bytes is not a §7 datagram (>= {_HEAD.size}, multiple of 8)")
    f = struct.unpack(f"<{len(data) // 8}d", data)
    return {
        "magic": f[0],
        "version": f[1],
        "seq": f[2],
        "echo": f[3],
        "time_s": f[4],
        "status": f[5],
        "count": f[6],
        "values": list(f[HEADER:]),
    }
