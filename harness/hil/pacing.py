"""Real-time pacing of the HIL bridge (docs/toolchain.md §8; docs/interfaces.md §7).

- :class:`Schedule`: an absolute schedule, period k starts at ``epoch + k·period`` on
  ``time.perf_counter_ns()`` (no drift, no accumulated sleep error). The bridge spins
  on the clock (polling its socket) until a period starts; a late period starts at once
  (catch-up), so a stall of the machine delays steps but never drops them. No
  SCHED_FIFO: with a 100 % spin the kernel's real-time cap throws the process off the
  core for tens of ms.
- :class:`PhaseAligner`: both sides pace on the same period; a bridge that *aligns* to
  its peer moves its epoch so that its periods start when the peer's do (seen through
  the peer's sender-time field, §7 index 4: θ = min(arrival − sender time) over a block
  of datagrams is the peer's epoch on our clock plus the shortest delivery). Aligned,
  each side's datagram of period k arrives well before period k+1 starts, and each side
  uses it there: one sample of delay, Jacobi coupling (§1).
"""

from __future__ import annotations

import time

__all__ = ["Schedule", "PhaseAligner", "percentiles"]


class Schedule:
    """Period k starts at ``epoch_ns + k * period_ns`` (perf_counter_ns)."""

    def __init__(self, period_s: float, start_ns: int | None = None) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s!r}")
        self.period_ns = int(round(period_s * 1e9))
        if self.period_ns < 1000:
            raise ValueError(f"period {period_s!r} s is below 1 µs: not a real-time rate this bridge can pace")
        self.epoch_ns = time.perf_counter_ns() if start_ns is None else int(start_ns)

    def deadline(self, k: int) -> int:
        """Start of period k (ns); the end of period k is ``deadline(k + 1)``."""
        return self.epoch_ns + k * self.period_ns

    def seconds(self, now_ns: int) -> float:
        """Our monotonic time from the epoch, s (the datagram's sender time, §7 index 4)."""
        return (now_ns - self.epoch_ns) * 1e-9

    def shift(self, delta_ns: int) -> None:
        self.epoch_ns += int(delta_ns)


class PhaseAligner:
    """Estimates the peer's epoch on our clock and the shift that aligns our periods to it.

    ``add(theta_ns)`` takes θ = arrival − sender time of every valid datagram. After the
    first ``first_block`` datagrams :meth:`correction` returns the whole phase error (in
    ``[-period/2, period/2)``); after each later ``block`` the error times ``gain`` if it
    exceeds ``deadband_ns``, at most a tenth of a period (slow tracking of a peer whose clock drifts, e.g. a real-time
    target's crystal), else 0.
    """

    def __init__(
        self, period_ns: int, first_block: int = 64, block: int = 1000, gain: float = 0.5, deadband_ns: int = 3000
    ) -> None:
        self.period_ns = int(period_ns)
        self.first_block, self.block, self.gain, self.deadband_ns = first_block, block, gain, deadband_ns
        self.theta_ns: int | None = None  # the estimate in use (min of the last complete block)
        self._block_min: int | None = None
        self._n = 0
        self.blocks = 0
        self.corrections: list[int] = []

    def add(self, theta_ns: int) -> bool:
        """One sample; True when a block is complete (then call :meth:`correction`)."""
        if self._block_min is None or theta_ns < self._block_min:
            self._block_min = theta_ns
        if self.theta_ns is None or (self.blocks == 0 and theta_ns < self.theta_ns):
            self.theta_ns = theta_ns  # provisional until the first block is complete
        self._n += 1
        if self._n >= (self.first_block if self.blocks == 0 else self.block):
            self.theta_ns = self._block_min
            self._block_min, self._n = None, 0
            self.blocks += 1
            return True
        return False

    def error_ns(self, epoch_ns: int) -> int:
        """Signed phase error of our epoch against the peer's, in [−period/2, period/2)."""
        if self.theta_ns is None:
            return 0
        p = self.period_ns
        return (self.theta_ns - epoch_ns + p // 2) % p - p // 2

    def correction(self, epoch_ns: int) -> int:
        """The epoch shift to apply now (ns), after a complete block."""
        e = self.error_ns(epoch_ns)
        if self.blocks <= 1:
            shift = e
        elif abs(e) > self.deadband_ns:
            cap = self.period_ns // 10
            shift = max(-cap, min(cap, int(e * self.gain)))
        else:
            shift = 0
        if shift:
            self.corrections.append(shift)
        return shift


def percentiles(values_ns, scale: float = 1e-3) -> dict[str, float | None]:
    """p50, p99 and max of a sequence of ns values, scaled (default µs); None for no values."""
    import numpy as np

    a = np.asarray(values_ns, dtype=float)
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {
        "p50": float(np.percentile(a, 50) * scale),
        "p99": float(np.percentile(a, 99) * scale),
        "max": float(a.max() * scale),
    }
