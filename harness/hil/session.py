"""One HIL run of a set-up FMU against its peer: connect, periods, safe state, statistics (docs/interfaces.md §7).

:class:`Session` is what :class:`~harness.hil.bridge.Bridge` builds once the FMU is
initialised and the socket bound:

- :meth:`Session.connect` — send ``holding`` datagrams until the peer is linked and one
  side has started (``align`` / ``start_after``, see :mod:`harness.hil.bridge`);
- :meth:`Session.period` — one period of the run: wait for its start (polling the
  socket), apply the newest valid datagram, step the FMU (or hold, or ramp: the
  watchdog's state), send; False when the run ends;
- :meth:`Session.run` — periods until the end; **any exception** in a period ends in the
  safe-state path (:meth:`Session.fail`: the controller ramps its voltages from the last
  finite output to the bias within the Δu bounds, paced, without the FMU; both sides then
  send ``stopped``) and the status ``error`` with the reason;
- :meth:`Session.stats` — the run's statistics (:mod:`harness.hil.stats`).

The FMU's outputs are checked every step: a NaN or infinite output is an error of the
FMU (it is never sent), and the ramp starts from the last finite output.
"""

from __future__ import annotations

import ctypes
import gc
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...plant_model.conventions import POSE_REF
from ..errors import FmuCallError, HarnessError
from ..fmu_base import InstanceBase
from .datagram import HOLDING, RAMPING, RUNNING, STATUS_NAMES, STOPPED
from .inject import Injector, InjectSpec
from .limits import SafeLimits
from .link import Link
from .records import Records
from .signals import CONTROLLER, SignalLists
from .verdict import RailCounter, connect_counts_apart, voltage_rails
from .watchdog import Watchdog

__all__ = ["SessionPlan", "Session", "one_line", "describe"]

STOP_DATAGRAMS = 3
CONNECT_SILENCE_S = 5.0  # a linked peer silent this long (or the watchdog, if longer) in the connect phase has gone
RAMP_PERIODS_MAX = 1_000_000  # the safe-state ramp after an error gives up after this many periods


def one_line(text: str) -> str:
    """``text`` with its line breaks and runs of blanks folded into single spaces."""
    return " ".join(str(text).split())


def describe(exc: BaseException, where: bool = True) -> str:
    """One line for an exception: its message (a harness error), else its type and message and
    (``where``) the line that raised it, for an error of the bridge itself."""
    if isinstance(exc, HarnessError):
        return one_line(str(exc))
    tb = traceback.extract_tb(exc.__traceback__) if where else None
    at = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
    return one_line(f"{type(exc).__name__}: {exc}{at}")


@dataclass
class SessionPlan:
    """What the bridge decided before the run (see :class:`~harness.hil.bridge.BridgeConfig`)."""

    side: str
    step_s: float
    n_steps: int | None
    watchdog_periods: int
    hold_periods: int
    follower: bool
    connect_timeout_s: float = 30.0
    start_after: int = 200
    reference_rows: np.ndarray | None = None  # controller: (n_steps, 6) led reference, SI
    limits: SafeLimits | None = None  # controller: the safe-state ramp
    inject: InjectSpec = field(default_factory=InjectSpec)
    seed: int = 0
    record: bool = False
    on_running: Callable[[str], Any] | None = None


class Session:
    """The connect and run phases of one bridge; see the module docstring."""

    def __init__(self, inst: InstanceBase, model: Any, link: Link, signals: SignalLists, plan: SessionPlan) -> None:
        self.inst, self.link, self.signals, self.plan = inst, link, signals, plan
        self.sch, self.codec = link.schedule, link.codec
        self.h = plan.step_s
        self.controller = plan.side == CONTROLLER
        names = {v.name: v for v in model.modelVariables}
        self.recv_vr, self.recv_buf = inst.arrays([names[n].valueReference for n in signals.receive])
        self.send_vr, self.send_buf = inst.arrays([names[n].valueReference for n in signals.send])
        for i, n in enumerate(signals.receive):
            start = names[n].start
            self.recv_buf[i] = float(start) if start not in (None, "") else 0.0
        inst.get_real(self.send_vr, self.send_buf)
        self.last_good: list[float] = []  # the last finite outputs: where a ramp starts
        self._check_outputs()
        self.ref_vr = self.ref_buf = None
        self._ref_ptr = 0
        if self.controller:
            if plan.reference_rows is None:
                raise ValueError("the controller side needs its reference rows")
            self.ref_vr, self.ref_buf = inst.arrays([names[n].valueReference for n in POSE_REF])
            self._ref_rows = np.ascontiguousarray(plan.reference_rows, dtype=np.float64)
            self._ref_ptr = self._ref_rows.ctypes.data
        self.ramp = plan.limits.ramp() if plan.limits is not None else None
        self.wd = Watchdog(plan.side, plan.watchdog_periods, plan.hold_periods, self.ramp, self.h)
        self.injector = Injector(plan.inject, link.send, plan.seed) if plan.inject.active else None
        rows = plan.n_steps if (self.controller and plan.n_steps is not None) else 0
        self.rec = Records(rows, signals, plan.record)
        self.seq = self.k = self.j = self.k0 = 0
        self.align_done = self.fmu_steps = self.misses = self.stale = 0
        self.last_fresh = 0
        self.status = RUNNING
        self.end_status, self.end_reason = "completed", "duration reached"
        self.stop_reason: str | None = None  # set from a signal handler (SIGTERM)
        self.first_start = self.last_end = 0
        self.connect_info: dict[str, Any] | None = None
        self._connect_counts: dict[str, Any] | None = None
        volts = signals.send if self.controller else signals.receive
        self.rails = RailCounter(volts, voltage_rails(inst))  # docs/running.md §4: saturated rows
        self.fmu_log: list[str] | None = None
        self.running = False
        self._finished = False

    # --- the pieces of a period --------------------------------------------------------
    def wait(self, dl: int) -> int:
        """Until period start ``dl``, polling the socket; returns the start time (ns)."""
        pc, poll = time.perf_counter_ns, self.link.poll
        now = pc()
        if now >= dl:  # late: start at once (catch-up); arrival times are not timed
            poll(now, False)
            return now
        while now < dl:
            poll(now)
            now = pc()
        poll(now)
        return now

    def _send(self, status: int) -> None:
        link = self.link
        d = self.codec.pack(self.seq, link.newest_seq, self.sch.seconds(time.perf_counter_ns()), status, self.send_buf)
        if self.injector is not None:
            self.injector.send(d, self.k, self.seq)
        else:
            link.send(d)
        self.seq += 1

    def _realign(self) -> None:
        link = self.link
        while self.align_done < link.align_blocks_done:
            self.align_done += 1
            shift = link.aligner.correction(self.sch.epoch_ns)
            if self.plan.follower and shift:
                self.sch.shift(shift)

    def _check_outputs(self) -> None:
        """Keep the FMU's outputs as the last good ones, or raise if one is not a finite number."""
        vals = self.send_buf[:]  # a list: ~1 µs, where iterating the ctypes array costs 3
        total = sum(vals)
        if total - total != 0.0:  # NaN or ±inf somewhere (or a sum past 1e308)
            for name, v in zip(self.signals.send, vals, strict=True):
                if v - v != 0.0:
                    raise HarnessError(f"FMU output {name} = {v!r} at step {self.j}: not a finite number")
        self.last_good = vals

    # --- connect -------------------------------------------------------------------------
    def connect(self) -> None:
        """Send ``holding`` until the run starts (§7 "connect"); raises :class:`HarnessError` on a timeout."""
        link, sch, plan = self.link, self.sch, self.plan
        gc.collect()
        gc.disable()
        link.discard_backlog()  # stale hellos queued while the FMU loaded: not this run's
        sch.epoch_ns = time.perf_counter_ns()
        connect_end = sch.epoch_ns + int(plan.connect_timeout_s * 1e9)
        last_fresh, silent = link.fresh, 0
        while True:
            now = self.wait(sch.epoch_ns + self.k * sch.period_ns)
            if self.stop_reason is not None:
                break
            silent = 0 if link.fresh != last_fresh else silent + 1
            last_fresh = link.fresh
            self._check_peer_present(silent)
            self._realign()
            if plan.follower:
                if link.newest is not None and link.newest[5] == RUNNING:
                    break
            elif link.newest is not None and link.received >= plan.start_after and link.aligner.blocks:
                self._send(RUNNING)  # the announcement: our initial outputs, running from the next period
                self.k += 1
                break
            if now > connect_end:
                raise self._connect_timeout()
            self._send(HOLDING)
            self.k += 1
        self.k0 = self.k
        self.connect_info = {"periods": self.k0, "wall_s": self.k0 * self.h, "peer_datagrams": link.received}
        self._connect_counts = link.counts()
        self.last_fresh = link.fresh - 1 if link.newest is not None else link.fresh  # the held datagram is new
        self.running = True
        if plan.on_running is not None:
            plan.on_running(plan.side)

    def _check_peer_present(self, silent: int) -> None:
        """Connect phase: a peer that was linked and then stopped or fell silent ends the wait at once."""
        link = self.link
        if link.newest is not None and link.newest[5] == STOPPED:
            raise HarnessError(
                f"the peer {link.peer_text} reported stopped during the connect phase (its run is over: start "
                "both sides again)"
            )
        limit = max(self.plan.watchdog_periods, int(round(CONNECT_SILENCE_S / self.h)))
        if link.linked and silent >= limit:
            raise HarnessError(
                f"the peer {link.peer_text} fell silent during the connect phase: no datagram for {silent} periods "
                f"({silent * self.h:g} s) after {link.received} valid ones (has it gone?)"
            )

    def _connect_timeout(self) -> HarnessError:
        link, t = self.link, f"{self.plan.connect_timeout_s:g} s"
        if not link.linked:
            foreign = ""
            if link.foreign:
                foreign = f"; {link.foreign} datagrams from other addresses ({', '.join(link.foreign_sources)})"
            return HarnessError(
                f"no valid datagram from the peer {link.peer_text} within {t} (listening on "
                f"{link.bound[0]}:{link.bound[1]}; malformed: {link.malformed}{foreign})"
            )
        if link.newest is None:
            return HarnessError(
                f"the peer {link.peer_text} sent {link.received} valid datagrams within {t} but never "
                f"{link.seq.resync_after} with sequence numbers in order: the link did not synchronise"
            )
        return HarnessError(
            f"the peer {link.peer_text} is linked but never started running within {t}: is it also "
            "aligning (--align peer)? one side must lead"
        )

    # --- run -------------------------------------------------------------------------------
    def run(self) -> None:
        """Periods until the run ends; an exception ends in the safe-state path (:meth:`fail`)."""
        try:
            while self.period():
                pass
        except KeyboardInterrupt:
            self._end("interrupted", "SIGINT (Ctrl-C)")
        except Exception as exc:
            try:
                self.fail(exc)
            except KeyboardInterrupt:  # Ctrl-C during the ramp: the error stays the reason
                self.wd.abandon(self.j, "SIGINT (Ctrl-C) during the safe-state ramp")
        finally:
            gc.enable()
            self.finish()

    def period(self) -> bool:
        """One period of the run phase (§7 "run"); False when the run ends (:attr:`end_status`)."""
        if self.stop_reason is not None:
            return self._end("interrupted", self.stop_reason)
        link, sch, wd, rec = self.link, self.sch, self.wd, self.rec
        k, j, T = self.k, self.j, sch.period_ns
        dl = sch.epoch_ns + k * T
        start = self.wait(dl)
        if j == 0:
            self.first_start = start
        fl = link.fresh
        fresh = fl != self.last_fresh
        self.last_fresh = fl
        if not fresh:
            self.stale += 1
        newest = link.newest
        peer_stopped = newest is not None and newest[5] == STOPPED
        if peer_stopped and not self.controller:
            return self._end("peer stopped", "the peer reported stopped")
        status = wd.tick(j, fresh, peer_stopped, start)
        if status == RUNNING or (status == HOLDING and not self.controller):
            self._step(fresh, newest, j)
        else:
            status = self._hold_or_ramp(status, fresh, newest, j)
        self.status = status
        if self.controller:
            self.rails.count(self.last_good)
        else:
            self.rails.count_received(fresh, newest)
        peer_seq = link.newest_seq
        rec.period(j, k, status, peer_seq, self.recv_buf, self.send_buf)
        seq = self.seq
        d = self.codec.pack(seq, peer_seq, (time.perf_counter_ns() - sch.epoch_ns) * 1e-9, status, self.send_buf)
        if self.injector is not None:
            self.injector.send(d, k, seq)
        else:
            link.send(d)
        self.seq = seq + 1
        if link.align_blocks_done > self.align_done:
            self._realign()
        end = time.perf_counter_ns()
        rec.jitter.append(start - dl)
        rec.steptime.append(end - start)
        if end > dl + T:
            self.misses += 1
        self.last_end = end
        self.k, self.j = k + 1, j + 1
        if wd.finished:
            return self._end("safe state", wd.events[-1]["reason"] if wd.events else "safe state")
        n = self.plan.n_steps
        return n is None or j + 1 < n

    def _step(self, fresh: bool, newest: tuple | None, j: int) -> None:
        """Running (or the plant holding): the newest datagram's values and the reference in, doStep, outputs out."""
        inst, h = self.inst, self.h
        if fresh:
            self.recv_buf[:] = newest[7:]
            inst.set_real(self.recv_vr, self.recv_buf)
        if self.controller:
            ctypes.memmove(self.ref_buf, self._ref_ptr + j * 48, 48)
            inst.set_real(self.ref_vr, self.ref_buf)
        inst.do_step(self.fmu_steps * h, h)
        self.fmu_steps += 1
        inst.get_real(self.send_vr, self.send_buf)
        self._check_outputs()

    def _hold_or_ramp(self, status: int, fresh: bool, newest: tuple | None, j: int) -> int:
        """The controller holding (record what arrives, do not step) or ramping; the status to send."""
        if status == RAMPING:
            self.wd.advance_ramp(j, self.send_buf)
            return self.wd.state
        if fresh and self.controller:
            self.recv_buf[:] = newest[7:]
        return status

    def _end(self, status: str, reason: str) -> bool:
        self.end_status, self.end_reason = status, reason
        return False

    # --- the safe-state path after an error ------------------------------------------------
    def fail(self, exc: BaseException) -> None:
        """End the run on ``exc``: status ``error`` with its reason, then the safe state (§7).

        Controller side: the voltages ramp from the last finite output to the bias within
        the Δu bounds, one step per period, paced and sent (``ramping``), without the FMU;
        plant side: it stops. Both then send ``stopped`` (:meth:`finish`).
        """
        reason = describe(exc)
        self.end_status, self.end_reason = "error", reason
        if isinstance(exc, FmuCallError):
            self.fmu_log = list(exc.log)[-20:]
        self.wd.fail(self.j, f"error: {reason}")
        if not (self.controller and self.ramp is not None):
            self.status = self.wd.state
            return
        self.send_buf[:] = self.last_good
        try:
            self._ramp_out()
        except Exception as again:  # the link or clock failing too: give up the ramp, keep the statistics
            self.wd.abandon(self.j, f"ramp abandoned: {describe(again)}")
        self.status = self.wd.state

    def _ramp_out(self) -> None:
        sch, wd = self.sch, self.wd
        for _ in range(RAMP_PERIODS_MAX):
            if wd.finished:
                return
            start = self.wait(sch.epoch_ns + self.k * sch.period_ns)
            wd.advance_ramp(self.j, self.send_buf)
            self.rec.period(self.j, self.k, wd.state, self.link.newest_seq, self.recv_buf, self.send_buf)
            self._send(wd.state)
            self.last_end = time.perf_counter_ns()
            if self.j == 0:
                self.first_start = start
            self.k, self.j = self.k + 1, self.j + 1
        raise HarnessError(f"the ramp did not reach the bias within {RAMP_PERIODS_MAX} periods")

    def finish(self) -> None:
        """Send ``stopped`` (three times), after anything the injector still holds; read what arrived."""
        if self._finished:
            return
        self._finished = True
        try:
            if self.injector is not None:
                self.injector.flush()
            for _ in range(STOP_DATAGRAMS):
                self.link.send(
                    self.codec.pack(
                        self.seq, self.link.newest_seq, self.sch.seconds(time.perf_counter_ns()), STOPPED, self.send_buf
                    )
                )
                self.seq += 1
        except Exception:  # the statistics matter more than the goodbye
            pass
        try:
            self.link.poll(time.perf_counter_ns())
        except Exception:  # e.g. a first datagram with another protocol version, after a failed connect
            pass

    # --- statistics ----------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """The run's statistics (README "What the statistics say")."""
        link, j, h = self.link, self.j, self.h
        counts = link.counts()
        wall = (self.last_end - self.first_start) * 1e-9 if self.j else 0.0
        if not self.running:
            final = STATUS_NAMES[HOLDING]  # what the connect phase sends
        elif self.end_status == "peer stopped":
            final = "stopped"
        else:
            final = STATUS_NAMES.get(self.status, self.status)
        out: dict[str, Any] = {
            "status": self.end_status,
            "reason": self.end_reason,
            "error": self.end_reason if self.end_status == "error" else None,
            "final_state": final,
            "steps": j,
            "fmu_steps": self.fmu_steps,
            "sim_time_s": j * h,
            "wall_s": wall,
            "achieved_rate_hz": (j / wall) if wall > 0 and j > 1 else None,
            "deadline_misses": self.misses,
            "deadline_miss_pct": 100.0 * self.misses / j if j else None,
            **self.rec.timing(),
            "datagrams": {**counts, "stale_periods": self.stale},  # both phases; the run's alone: run_datagrams
            "run_datagrams": connect_counts_apart(counts, self._connect_counts),
            "saturated_rows": self.rails.rows,
            "rails_V": list(self.rails.rails) if self.rails.rails else None,
            "injected": self.injector.counts() if self.injector is not None else None,
            "safe_state_events": self.wd.events,
            "alignment": {
                "mode": "aligned to the peer" if self.plan.follower else "leading",
                "phase_error_us": link.aligner.error_ns(self.sch.epoch_ns) / 1e3 if link.aligner.theta_ns else None,
                "corrections_us": [c / 1e3 for c in link.aligner.corrections[:20]],
            },
        }
        if self.connect_info is not None:
            out["connect"] = {**self.connect_info, "datagrams": self._connect_counts}
        if self.fmu_log is not None:
            out["fmu_log"] = self.fmu_log
        return out

    def tracking(self, reference: Any) -> dict[str, Any]:
        return self.rec.tracking(reference, self.j, self.h)

    def write_trace(self, path: str | Path) -> None:
        self.rec.write_trace(path, self.h)
