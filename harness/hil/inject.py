"""Seeded fault injection on the sending side of the HIL link (``--inject``; docs/interfaces.md §7).

``drop=0.1,reorder=0.02,duplicate=0.02,spike=2x0.01``: per datagram, one draw decides
(exclusively) drop, duplicate or reorder; independently, with the spike rate, the link
stalls for N periods (a delay spike). What each fault does, and what the receiver then
counts (its counts match these to within the run's edges):

- drop: not sent (receiver: lost);
- duplicate: sent twice in a row (receiver: duplicate);
- reorder: held back and sent right after the next datagram that goes out (receiver:
  out-of-order; a datagram already held makes this one go out normally);
- spike: this datagram and all that follow for N periods are queued, then released in
  order (receiver: late, and stale periods; not lost, not reordered).

Everything queued or held goes out when the bridge stops (:meth:`Injector.flush`).
"""

from __future__ import annotations

import random
from array import array
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import HarnessError

__all__ = ["InjectSpec", "Injector", "parse_inject", "LOG_LIMIT"]

LOG_LIMIT = 200_000


@dataclass(frozen=True)
class InjectSpec:
    drop: float = 0.0
    reorder: float = 0.0
    duplicate: float = 0.0
    spike_periods: int = 0
    spike_rate: float = 0.0

    @property
    def active(self) -> bool:
        return bool(self.drop or self.reorder or self.duplicate or (self.spike_rate and self.spike_periods))

    def as_dict(self) -> dict:
        return {
            "drop": self.drop,
            "reorder": self.reorder,
            "duplicate": self.duplicate,
            "spike_periods": self.spike_periods,
            "spike_rate": self.spike_rate,
        }


def _rate(key: str, text: str, option: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise HarnessError(f"{option}: {key}={text!r} is not a number (a rate 0 … 1)") from None
    if not 0.0 <= x <= 1.0:
        raise HarnessError(f"{option}: {key}={text!r} is not a rate between 0 and 1")
    return x


def parse_inject(text: str | None, option: str = "--inject") -> InjectSpec:
    """``drop=R,reorder=R,duplicate=R,spike=NxR`` (any subset) → :class:`InjectSpec`."""
    if not text:
        return InjectSpec()
    values: dict = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        key, eq, val = part.partition("=")
        key = key.strip().lower()
        if not eq:
            raise HarnessError(f"{option}: {part!r} is not KEY=VALUE (keys: drop, reorder, duplicate, spike)")
        if key in values:
            raise HarnessError(f"{option}: {key!r} given twice")
        if key in ("drop", "reorder", "duplicate"):
            values[key] = _rate(key, val, option)
        elif key == "spike":
            n, x, r = val.lower().partition("x")
            if not x or not n.strip().isdigit() or int(n) < 1:
                raise HarnessError(f"{option}: spike={val!r} must be NxRATE, N periods >= 1, e.g. spike=2x0.01")
            values["spike_periods"], values["spike_rate"] = int(n), _rate("spike rate", r, option)
        else:
            raise HarnessError(f"{option}: unknown fault {key!r} (drop, reorder, duplicate, spike)")
    if values.get("drop", 0) + values.get("reorder", 0) + values.get("duplicate", 0) > 1.0:
        raise HarnessError(f"{option}: drop + reorder + duplicate = more than 1 ({text!r})")
    return InjectSpec(**values)


class Injector:
    """Between the bridge and ``send(bytes)``: applies :class:`InjectSpec`, counts what it did."""

    def __init__(self, spec: InjectSpec, send: Callable[[bytes], None], seed: int = 0) -> None:
        self.spec = spec
        self._send = send
        self._rng = random.Random(seed)
        self.seed = seed
        self._held: bytes | None = None
        self._queue: list[bytes] = []
        self._stall_until = -1
        self.offered = 0
        self._log: dict[str, array] = {k: array("q") for k in ("dropped", "duplicated", "reordered")}
        self.dropped = self.duplicated = self.reordered = self.spikes = self.delayed = 0
        self._p_drop = spec.drop
        self._p_dup = spec.drop + spec.duplicate
        self._p_reorder = spec.drop + spec.duplicate + spec.reorder

    def send(self, data: bytes | memoryview, period: int, seq: int = -1) -> None:
        """Offer our datagram ``seq`` of ``period`` (copied: the bridge reuses its buffer)."""
        self.offered += 1
        if self._queue and period >= self._stall_until:
            self._release()
        u = self._rng.random()
        if u < self._p_drop:
            self.dropped += 1
            self._log["dropped"].append(seq)
            return
        b = bytes(data)
        if u < self._p_dup:
            self.duplicated += 1
            self._log["duplicated"].append(seq)
            items = [b, b]
        elif u < self._p_reorder and self._held is None:
            self.reordered += 1
            self._log["reordered"].append(seq)
            self._held = b
            items = []
        else:
            items = [b]
        if items and self._held is not None:
            items.insert(1, self._held)
            self._held = None
        sp = self.spec
        if sp.spike_rate and period >= self._stall_until and self._rng.random() < sp.spike_rate:
            self.spikes += 1
            self._stall_until = period + sp.spike_periods
        if period < self._stall_until:
            self.delayed += len(items)
            self._queue.extend(items)
        else:
            for it in items:
                self._send(it)

    def _release(self) -> None:
        q, self._queue = self._queue, []
        for it in q:
            self._send(it)

    def flush(self) -> None:
        """Send whatever is queued or held (the bridge stops)."""
        self._release()
        if self._held is not None:
            held, self._held = self._held, None
            self._send(held)

    def counts(self) -> dict:
        """What was injected, with the sequence numbers each fault hit (``seqs``, at most
        :data:`LOG_LIMIT` each) so a receiver's counts can be compared over the range it saw."""
        return {
            "seed": self.seed,
            **self.spec.as_dict(),
            "offered": self.offered,
            "dropped": self.dropped,
            "duplicated": self.duplicated,
            "reordered": self.reordered,
            "spikes": self.spikes,
            "delayed": self.delayed,
            "seqs": {k: v[:LOG_LIMIT].tolist() for k, v in self._log.items()},
        }
