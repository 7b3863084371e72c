"""The HIL bridge's watchdog and safe state (docs/interfaces.md §7, status field index 5).

A *valid* datagram here is one that became the newest (malformed, duplicate and
out-of-order datagrams do not feed the watchdog). With no valid datagram for
``watchdog_periods`` periods *of wall time* (N·h since the last one was read, checked at
every period start) the bridge leaves ``running``. Wall time, not a count of executed
periods: a bridge catching up after a stall of its own runs many periods back to back
and must not mistake that for a silent peer.

controller side
    1. **holding** (status 1): the DMPC is no longer stepped; the bridge keeps sending its
       last output. If valid datagrams return during the hold, the bridge recovers
       (back to running, event ``recovered``).
    2. after ``hold_periods`` more periods (wall time) without a valid datagram: **ramping** (status
       2): every voltage of the send list (``V_1 … V_6``) moves towards its bias by at most
       the Δu bound of its leg per sample (``du_max_in`` legs 1-3, ``du_max_out`` legs 4-6),
       both taken from the FMU (:mod:`harness.hil.limits`). No recovery once the ramp has
       started: the link was gone for the whole hold, so the bridge finishes the ramp.
    3. **stopped** (status 3) when every voltage is at the bias: the bridge sends
       ``stopped`` and ends the run.
    A peer that reports ``stopped`` sends the controller straight to the ramp.

plant side
    **holding** (status 1): the plant keeps running on its last input (a real stage's
    amplifiers hold their last command); it recovers when valid datagrams return. After
    ``hold_periods`` periods of hold it stops (safe-state event ``stopped``). A peer that
    reports ``stopped`` ends the plant's run normally (no safe-state event).

An error of the bridge itself (:meth:`Watchdog.fail`) sends the controller to the ramp
and stops the plant, whatever the state.

Every transition is an event ``{time_s, period, event, reason}`` in the statistics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .datagram import HOLDING, RAMPING, RUNNING, STOPPED
from .signals import CONTROLLER

__all__ = ["Watchdog", "Ramp"]


class Ramp:
    """Moves selected slots of a value buffer to their targets by at most ``steps[i]`` per call.

    ``target``: one value for every slot, or one per slot (the bias of each voltage).
    """

    def __init__(self, slots: Sequence[int], target: float | Sequence[float], steps: Sequence[float]) -> None:
        if len(slots) != len(steps):
            raise ValueError(f"{len(slots)} ramp slots but {len(steps)} step bounds")
        targets = [float(target)] * len(slots) if isinstance(target, int | float) else [float(t) for t in target]
        if len(targets) != len(slots):
            raise ValueError(f"{len(slots)} ramp slots but {len(targets)} targets")
        for s in steps:
            if not (s > 0 and math.isfinite(s)):
                raise ValueError(f"ramp step bound {s!r} must be a finite value > 0 V")
        for t in targets:
            if not math.isfinite(t):
                raise ValueError(f"ramp target {t!r} must be finite")
        self.slots = list(slots)
        self.targets = targets
        self.target = targets[0] if targets else 0.0
        self.steps = [float(s) for s in steps]

    def advance(self, buf) -> bool:
        """One sample of the ramp on ``buf``; True when every slot is at its target.

        A slot that is not a finite number (an FMU output gone bad) is set to its target.
        """
        done = True
        for i, tgt, du in zip(self.slots, self.targets, self.steps, strict=True):
            v = buf[i]
            d = tgt - v
            if d > du:
                buf[i] = v + du
                done = False
            elif d < -du:
                buf[i] = v - du
                done = False
            else:
                buf[i] = tgt
        return done


class Watchdog:
    """The state machine above; :meth:`tick` once per period with whether a valid datagram came."""

    def __init__(self, side: str, watchdog_periods: int, hold_periods: int, ramp: Ramp | None, step_s: float) -> None:
        if watchdog_periods < 1:
            raise ValueError(f"--watchdog-periods {watchdog_periods} must be >= 1")
        if hold_periods < 0:
            raise ValueError(f"--hold-periods {hold_periods} must be >= 0")
        self.side = side
        self.watchdog_periods = int(watchdog_periods)
        self.hold_periods = int(hold_periods)
        self.ramp = ramp
        self.step_s = step_s
        self.state = RUNNING
        self.period_ns = int(round(step_s * 1e9))
        self.limit_ns = self.watchdog_periods * self.period_ns
        self.hold_ns = self.hold_periods * self.period_ns
        self.last_valid_ns: int | None = None
        self.silent_ns = 0
        self._hold_start_ns = 0
        self.events: list[dict] = []
        self.finished = False  # the bridge should end the run (after sending this period's datagram)

    def _event(self, period: int, event: str, reason: str) -> None:
        self.events.append(
            {
                "time_s": period * self.step_s,
                "period": period,
                "event": event,
                "reason": reason,
                "silent_s": self.silent_ns * 1e-9,
            }
        )

    def _silence(self) -> str:
        return f"no valid datagram for {self.silent_ns * 1e-6:.2f} ms"

    def tick(self, period: int, fresh: bool, peer_stopped: bool, now_ns: int) -> int:
        """Advance one period (started at ``now_ns``); returns the status to act on and send (§7 index 5)."""
        if fresh or self.last_valid_ns is None:
            self.last_valid_ns = now_ns
        self.silent_ns = now_ns - self.last_valid_ns
        st = self.state
        if st == RUNNING:
            if peer_stopped and self.side == CONTROLLER:
                self._start_ramp(period, "peer reported stopped")
            elif self.silent_ns >= self.limit_ns:
                self.state, self._hold_start_ns = HOLDING, now_ns
                self._event(period, "hold", f"{self._silence()} (watchdog {self.watchdog_periods} periods)")
        elif st == HOLDING:
            if peer_stopped and self.side == CONTROLLER:
                self._start_ramp(period, "peer reported stopped")
            elif fresh:
                self.state = RUNNING
                self._event(period, "recovered", "valid datagrams again during the hold")
            elif now_ns - self._hold_start_ns >= self.hold_ns:
                why = f"{self._silence()} (watchdog {self.watchdog_periods} + hold {self.hold_periods} periods)"
                if self.side == CONTROLLER:
                    self._start_ramp(period, why)
                else:
                    self.state, self.finished = STOPPED, True
                    self._event(period, "stopped", why)
        return self.state

    def _start_ramp(self, period: int, reason: str) -> None:
        self.state = RAMPING
        self._event(period, "ramp", f"{reason}; ramping to the bias within the Δu bounds")

    def advance_ramp(self, period: int, buf) -> None:
        """During RAMPING: one ramp sample on the send buffer; STOPPED when done."""
        if self.ramp is None or self.ramp.advance(buf):
            self.state, self.finished = STOPPED, True
            self._event(period, "stopped", "every voltage at the bias")

    def fail(self, period: int, reason: str) -> None:
        """The bridge failed (an exception in its loop): controller to the ramp, plant stopped."""
        if self.finished:
            return
        if self.side == CONTROLLER and self.ramp is not None:
            if self.state != RAMPING:
                self._start_ramp(period, reason)
        else:
            self.state, self.finished = STOPPED, True
            self._event(period, "stopped", reason)

    def abandon(self, period: int, reason: str) -> None:
        """The ramp itself cannot go on: stopped where it is."""
        self.state, self.finished = STOPPED, True
        self._event(period, "stopped", reason)
