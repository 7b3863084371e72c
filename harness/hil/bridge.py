"""The HIL bridge: one FMU paced in real time against a remote peer over UDP (INTERFACES.md §7).

One bridge runs either the controller FMU (DMPC or PID: inputs ``x_ref … z_ref``,
``x_meas … z_meas``, outputs ``V_1 … V_6``) or the StagePlant FMU (inputs ``V_1 …
V_6``, outputs ``x_meas … z_meas``); the side is detected from the FMU's variables.
Two bridges on one machine close the loop; a real-time target can replace either.

Phases of a run
    **connect** — the bridge sends ``holding`` datagrams (status 1) carrying its FMU's
    initial outputs every period and waits (``connect_timeout_s``) for the peer. The
    peer's first datagram is checked for protocol version and value count: a mismatch
    stops the bridge with a message naming both (:class:`ProtocolMismatchError`).

    **start** — one side *leads*, the other *aligns* (``align``: ``auto`` = the plant
    side aligns to its peer, the controller side leads; ``peer`` / ``none`` force it;
    pass ``--align peer`` to the bridge facing a real-time target, whose clock then
    rules). The aligning side moves its schedule so its periods start when the peer's
    do (:class:`~harness.hil.pacing.PhaseAligner`) and starts stepping at the first
    period in which it holds a ``running`` datagram. The leader, after ``start_after``
    valid datagrams from the peer, sends one ``running`` datagram with its initial
    outputs, and steps from the next period on; so both step 0 fall in the same period.

    **run** — every period k: spin (polling the socket) until the period starts, take
    the newest valid datagram held, set the FMU's inputs (controller: also the local
    reference, led by the preview L), ``doStep``, send the outputs. Each side uses the
    datagram the peer sent in the previous period: one sample of delay, the Jacobi
    coupling of §1 (u(k−1) applied by the plant at step k). A period that starts late
    runs at once (catch-up; no step is dropped), never waiting past its deadline.

    **end** — duration reached, the peer reports ``stopped``, the watchdog's safe state
    (:mod:`harness.hil.watchdog`: hold, then ramp to the bias within the Δu bounds and
    stop; recovery during the hold only), SIGTERM or Ctrl-C: the bridge sends three
    ``stopped`` datagrams and writes the statistics (:mod:`harness.hil.stats`).

``gc.disable()`` during the loop; no SCHED_FIFO (TOOLCHAIN.md "Real time at 10 kHz").
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import threading
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import read_model_description

from ...controller.references import LeadingReference, load_reference_csv, scenario_reference
from ...plant_model.parameters import load_parameters
from ..errors import FmuCallError, HarnessError
from ..fmu_instance import FmuInstance
from .datagram import HOLDING, RAMPING, RUNNING, STATUS_NAMES, STOPPED, Codec, ProtocolMismatchError
from .inject import Injector, InjectSpec
from .link import Link
from .pacing import Schedule, percentiles
from .signals import CONTROLLER, PLANT, POSE_MEAS, POSE_REF, VOLTAGES, detect_side, load_signals
from .stats import pose_times, tracking_errors, write_json, write_trace
from .watchdog import Ramp, Watchdog

__all__ = ["BridgeConfig", "Bridge", "DEFAULT_PORTS", "run_bridge"]

DEFAULT_PORTS = {CONTROLLER: 50001, PLANT: 50002}  # each side binds its own and sends to the other's
PLANT_HOLD_PERIODS = 10_000
STOP_DATAGRAMS = 3
WARM_UP_STEPS = 50


@dataclass
class BridgeConfig:
    """Everything ``stage6dof hil serve`` takes (addresses None: loopback, the side's default ports)."""

    fmu: Path
    bind: tuple[str, int] | None = None
    peer: tuple[str, int] | None = None
    signals: Path | None = None
    duration_s: float | None = None
    stats: Path | None = None
    scenario: str | None = None
    reference_csv: Path | None = None
    preview: int = 0
    inject: InjectSpec = field(default_factory=InjectSpec)
    seed: int = 0
    watchdog_periods: int = 100
    hold_periods: int | None = None  # None: = watchdog_periods (controller), 10 000 (plant)
    step_s: float | None = None
    align: str = "auto"
    record: Path | None = None
    connect_timeout_s: float = 30.0
    start_after: int = 200
    set_values: dict[str, str] = field(default_factory=dict)
    cpu: int | None = None
    on_running: Any = None  # called once, with the side, when the run phase starts (the CLI prints a line)


class Bridge:
    """Set up with :class:`BridgeConfig`; :meth:`run` returns the statistics (also written to ``stats``)."""

    def __init__(self, cfg: BridgeConfig) -> None:
        self.cfg = cfg
        self._stop_reason: str | None = None
        self.stats: dict[str, Any] = {}

    # --- set-up ------------------------------------------------------------------------
    def _checks(self) -> None:
        cfg = self.cfg
        if cfg.align not in ("auto", "peer", "none"):
            raise HarnessError(f"--align {cfg.align!r} is not one of auto, peer, none")
        if cfg.duration_s is not None and not cfg.duration_s > 0:
            raise HarnessError(f"--duration {cfg.duration_s!r} must be > 0 s")
        if cfg.step_s is not None and not cfg.step_s > 0:
            raise HarnessError(f"--step {cfg.step_s!r} must be > 0 s")
        if cfg.watchdog_periods < 1:
            raise HarnessError(f"--watchdog-periods {cfg.watchdog_periods} must be >= 1")
        if cfg.hold_periods is not None and cfg.hold_periods < 0:
            raise HarnessError(f"--hold-periods {cfg.hold_periods} must be >= 0")
        if cfg.preview < 0:
            raise HarnessError(f"--preview {cfg.preview} must be >= 0")
        if not cfg.connect_timeout_s > 0:
            raise HarnessError(f"--connect-timeout {cfg.connect_timeout_s!r} must be > 0 s")
        if not Path(cfg.fmu).is_file():
            raise HarnessError(f"--fmu {cfg.fmu}: no such file (build the FMUs with `stage6dof build`)")

    def _set_parameters(self, inst: FmuInstance, model: Any, side: str, h: float) -> dict[str, Any]:
        cfg = self.cfg
        names = {v.name: v for v in model.modelVariables}
        applied: dict[str, Any] = {}
        if side == CONTROLLER:
            if "sample_time" in names:
                applied["sample_time"] = h
            if "preview_samples" in names:
                applied["preview_samples"] = int(cfg.preview)
            elif cfg.preview:
                raise HarnessError(f"--preview {cfg.preview}: {cfg.fmu} has no preview_samples parameter (PID: 0)")
        for name, text in cfg.set_values.items():
            v = names.get(name)
            if v is None or v.causality != "parameter":
                raise HarnessError(f"--set {name}={text}: {cfg.fmu} has no parameter {name!r}")
            try:
                if v.type == "Real":
                    value: Any = float(text)
                elif v.type in ("Integer", "Enumeration"):
                    value = int(text)
                elif v.type == "Boolean":
                    if text.lower() not in ("true", "false", "1", "0"):
                        raise ValueError(text)
                    value = text.lower() in ("true", "1")
                else:
                    value = text
            except ValueError:
                raise HarnessError(f"--set {name}={text!r}: not a valid {v.type} value") from None
            applied[name] = value
        for name, value in applied.items():
            inst.set_value(name, value)
        return applied

    # --- the run ------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        cfg = self.cfg
        self._checks()
        if cfg.cpu is not None:
            try:
                os.sched_setaffinity(0, {int(cfg.cpu)})
            except OSError as exc:
                raise HarnessError(f"--cpu {cfg.cpu}: cannot pin the bridge: {exc.strerror}") from exc
        model = read_model_description(str(cfg.fmu))
        side = detect_side(model, cfg.fmu)
        signals = load_signals(cfg.signals, side, model, cfg.fmu)
        params = load_parameters()
        h = float(cfg.step_s if cfg.step_s is not None else params.sample_time)
        other = PLANT if side == CONTROLLER else CONTROLLER
        bind = cfg.bind or ("127.0.0.1", DEFAULT_PORTS[side])
        peer = cfg.peer or ("127.0.0.1", DEFAULT_PORTS[other])
        follower = cfg.align == "peer" or (cfg.align == "auto" and side == PLANT)
        reference = None
        if side == CONTROLLER:
            if (cfg.scenario is None) == (cfg.reference_csv is None):
                raise HarnessError(
                    "the controller side takes its reference locally: give --scenario NAME "
                    "or --reference FILE.csv (one of them)"
                )
            reference = (
                load_reference_csv(cfg.reference_csv, params)
                if cfg.reference_csv is not None
                else scenario_reference(cfg.scenario, params)
            )
            duration = cfg.duration_s if cfg.duration_s is not None else reference.duration_s
        else:
            if cfg.scenario is not None or cfg.reference_csv is not None:
                raise HarnessError(f"{cfg.fmu} is a plant: --scenario/--reference belong to the controller side")
            if cfg.preview:
                raise HarnessError(f"{cfg.fmu} is a plant: --preview belongs to the controller side")
            duration = cfg.duration_s
        n_steps = None if duration is None else max(1, int(round(duration / h)))
        hold = (
            cfg.hold_periods
            if cfg.hold_periods is not None
            else (cfg.watchdog_periods if side == CONTROLLER else PLANT_HOLD_PERIODS)
        )

        schedule = Schedule(h)
        codec = Codec(len(signals.send), len(signals.receive))
        link = Link(bind, peer, codec, schedule)
        inst: FmuInstance | None = None
        self.stats = stats = {
            "bridge": {
                "side": side,
                "fmu": str(cfg.fmu),
                "guid": model.guid,
                "bind": f"{link.bound[0]}:{link.bound[1]}",
                "peer": link.peer_text,
                "step_s": h,
                "align": "peer" if follower else "lead",
                "signals": {"receive": list(signals.receive), "send": list(signals.send)},
                "watchdog_periods": cfg.watchdog_periods,
                "watchdog_s": cfg.watchdog_periods * h,
                "hold_periods": hold,
                "duration_s": duration,
                "protocol_version": 1,
                "reference": reference.name if reference is not None else None,
                "preview_samples": cfg.preview if side == CONTROLLER else None,
            },
            "status": "error",
            "reason": None,
            "error": None,
        }
        old_term = None
        in_main = threading.current_thread() is threading.main_thread()
        try:
            inst = FmuInstance(side, cfg.fmu, model)
            stats["bridge"]["parameters"] = self._set_parameters(inst, model, side, h)
            inst.setup(0.0, None if n_steps is None else n_steps * h)
            inst.enter_initialization()
            inst.exit_initialization()
            stats["bridge"]["warm_up_steps"] = self._warm_up(inst, model, h)
            if in_main:
                old_term = signal.signal(signal.SIGTERM, self._on_sigterm)
            self._loop(inst, model, side, signals, link, schedule, codec, params, h, n_steps, hold, follower, reference)
        except ProtocolMismatchError as exc:
            stats["status"], stats["error"] = "error", str(exc)
            raise
        except FmuCallError as exc:
            stats["status"], stats["error"] = "error", str(exc)
            stats["fmu_log"] = list(exc.log)[-20:]
            raise
        except HarnessError as exc:
            stats["status"], stats["error"] = "error", str(exc)
            raise
        except KeyboardInterrupt:
            stats["status"], stats["reason"] = "interrupted", "SIGINT (Ctrl-C) before the run started"
            raise
        finally:
            gc.enable()
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
            if inst is not None:
                try:
                    if stats.get("status") != "error":
                        inst.terminate()
                except FmuCallError:
                    pass
                inst.close()
            link.close()
            if cfg.stats is not None:
                write_json(cfg.stats, stats)
        return stats

    @staticmethod
    def _warm_up(inst: FmuInstance, model: Any, h: float, steps: int = WARM_UP_STEPS) -> int:
        """A few doSteps on the initial inputs, then the FMU state restored (fmi2Get/SetFMUstate).

        The first doStep of a Python FMU costs milliseconds (first calls, allocations); the
        run's step 0 must not. Skipped (0) when the FMU cannot get and set its state.
        """
        if not getattr(model.coSimulation, "canGetAndSetFMUstate", False):
            return 0
        slave = inst.slave
        state = inst._guarded("fmi2GetFMUstate", slave.getFMUstate)
        try:
            for k in range(steps):
                inst.do_step(k * h, h)
        finally:
            inst._guarded("fmi2SetFMUstate", lambda: slave.setFMUstate(state))
            inst._guarded("fmi2FreeFMUstate", lambda: slave.freeFMUstate(state))
        inst.time = 0.0
        return steps

    def _on_sigterm(self, signum: int, frame: Any) -> None:
        self._stop_reason = "SIGTERM"

    def _loop(
        self,
        inst,
        model,
        side,
        signals,
        link: Link,
        sch: Schedule,
        codec: Codec,
        params,
        h: float,
        n_steps: int | None,
        hold: int,
        follower: bool,
        reference,
    ) -> None:
        cfg = self.cfg
        stats = self.stats
        names = {v.name: v for v in model.modelVariables}
        recv_vr, recv_buf = FmuInstance.arrays([names[n].valueReference for n in signals.receive])
        send_vr, send_buf = FmuInstance.arrays([names[n].valueReference for n in signals.send])
        for i, n in enumerate(signals.receive):
            start = names[n].start
            recv_buf[i] = float(start) if start not in (None, "") else 0.0
        inst.get_real(send_vr, send_buf)
        n_recv = len(recv_buf)
        controller = side == CONTROLLER
        ref_vr = ref_buf = None
        ref_rows = None
        if controller:
            ref_vr, ref_buf = FmuInstance.arrays([names[n].valueReference for n in POSE_REF])
            lead = LeadingReference(reference, int(cfg.preview), h)
            ref_rows = np.ascontiguousarray(lead.sample_steps(n_steps), dtype=np.float64)
        # safe state
        ramp = None
        if controller:
            du = list(params.du_max)
            for key, legs in (("du_max_in", (0, 1, 2)), ("du_max_out", (3, 4, 5))):
                if key in cfg.set_values:
                    for leg in legs:
                        du[leg] = float(cfg.set_values[key])
            slots = [i for i, n in enumerate(signals.send) if n in VOLTAGES]
            ramp = Ramp(slots, params.V_bias, [du[VOLTAGES.index(signals.send[i])] for i in slots])
            stats["bridge"]["safe_state"] = {"V_bias": params.V_bias, "du_max_per_sample": du}
        wd = Watchdog(side, cfg.watchdog_periods, hold, ramp, h)
        injector = Injector(cfg.inject, link.send, cfg.seed) if cfg.inject.active else None
        # per-step records
        pose_cols = (
            [signals.receive.index(n) for n in POSE_MEAS] if all(n in signals.receive for n in POSE_MEAS) else None
        )
        rec_rows = n_steps if (controller and n_steps is not None) else 0
        recv_rec = np.zeros((rec_rows, n_recv))
        running_rec = np.zeros(rec_rows, dtype=bool)
        peer_seq_rec = np.full(rec_rows, -1, dtype=np.int64)  # the newest peer datagram each period
        rb = 8 * n_recv
        recv_rec_ptr = recv_rec.ctypes.data
        ref_ptr = ref_rows.ctypes.data if ref_rows is not None else 0
        ref_b = 8 * 6
        trace = array("d") if cfg.record is not None else None
        jitter = array("q")
        steptime = array("q")

        pc = time.perf_counter_ns
        poll = link.poll
        pack = codec.pack
        lsend = link.send
        isend = injector.send if injector is not None else None
        memmove = ctypes.memmove
        set_real, get_real, do_step = inst.set_real, inst.get_real, inst.do_step
        T = sch.period_ns
        seq = 0
        k = 0
        align_done = 0

        def wait(dl: int) -> int:
            """Until period start ``dl``, polling the socket; returns the start time (ns)."""
            now = pc()
            if now >= dl:  # late: start at once (catch-up); arrival times are not timed
                poll(now, False)
                return now
            while now < dl:
                poll(now)
                now = pc()
            poll(now)
            return now

        def hello(status: int) -> None:
            nonlocal seq
            d = pack(seq, link.newest_seq, sch.seconds(pc()), status, send_buf)
            if isend is not None:
                isend(d, k, seq)
            else:
                lsend(d)
            seq += 1

        def realign() -> None:
            nonlocal align_done
            while align_done < link.align_blocks_done:
                align_done += 1
                shift = link.aligner.correction(sch.epoch_ns)
                if follower and shift:
                    sch.shift(shift)

        # --- connect ---------------------------------------------------------------------
        gc.collect()
        gc.disable()
        link.discard_backlog()  # stale hellos queued while the FMU loaded: not this run's
        sch.epoch_ns = pc()
        connect_end = sch.epoch_ns + int(cfg.connect_timeout_s * 1e9)
        while True:
            now = wait(sch.epoch_ns + k * T)
            if self._stop_reason is not None:
                break
            if link.align_blocks_done > align_done:
                realign()
            if follower:
                if link.newest is not None and link.newest[5] == RUNNING:
                    break
            elif link.received >= cfg.start_after and link.aligner.blocks:
                hello(RUNNING)  # the announcement: our initial outputs, running from the next period
                k += 1
                break
            if now > connect_end:
                if not link.linked:
                    raise HarnessError(
                        f"no valid datagram from the peer {link.peer_text} within "
                        f"{cfg.connect_timeout_s:g} s (listening on {stats['bridge']['bind']}; "
                        f"malformed: {link.malformed})"
                    )
                raise HarnessError(
                    f"the peer {link.peer_text} is linked but never started running within "
                    f"{cfg.connect_timeout_s:g} s: is it also aligning (--align peer)? one side "
                    "must lead"
                )
            hello(HOLDING)
            k += 1
        k0 = k
        stats["connect"] = {"periods": k0, "wall_s": k0 * h, "peer_datagrams": link.received}
        if cfg.on_running is not None:
            cfg.on_running(side)

        # --- run -------------------------------------------------------------------------
        j = 0
        fmu_steps = 0
        misses = 0
        stale = 0
        last_fresh = link.fresh - 1 if link.newest is not None else link.fresh  # the held datagram is new to us
        status = RUNNING
        end_status, end_reason = "completed", "duration reached"
        first_start = last_end = pc()
        try:
            while True:
                if self._stop_reason is not None:
                    end_status, end_reason = "interrupted", self._stop_reason
                    break
                dl = sch.epoch_ns + k * T
                start = wait(dl)
                if j == 0:
                    first_start = start
                fl = link.fresh
                fresh = fl != last_fresh
                last_fresh = fl
                if not fresh:
                    stale += 1
                newest = link.newest
                peer_stopped = newest is not None and newest[5] == STOPPED
                if peer_stopped and not controller:
                    end_status, end_reason = "peer stopped", "the peer reported stopped"
                    break
                status = wd.tick(j, fresh, peer_stopped, start)
                if status == RUNNING or (status == HOLDING and not controller):
                    if fresh:
                        recv_buf[:] = newest[7:]
                        set_real(recv_vr, recv_buf)
                    if controller:
                        memmove(ref_buf, ref_ptr + j * ref_b, ref_b)
                        set_real(ref_vr, ref_buf)
                    do_step(fmu_steps * h, h)
                    fmu_steps += 1
                    get_real(send_vr, send_buf)
                elif status == RAMPING:
                    wd.advance_ramp(j, send_buf)
                    status = wd.state
                elif fresh and controller:
                    recv_buf[:] = newest[7:]  # holding: record what arrives, do not step
                if j < rec_rows:
                    memmove(recv_rec_ptr + j * rb, recv_buf, rb)
                    running_rec[j] = status == RUNNING
                    peer_seq_rec[j] = link.newest_seq
                d = pack(seq, link.newest_seq, (pc() - sch.epoch_ns) * 1e-9, status, send_buf)
                if isend is not None:
                    isend(d, k, seq)
                else:
                    lsend(d)
                seq += 1
                if trace is not None:
                    trace.extend((k, j, status, link.newest_seq))
                    trace.extend(recv_buf)
                    trace.extend(send_buf)
                if link.align_blocks_done > align_done:
                    realign()
                end = pc()
                jitter.append(start - dl)
                steptime.append(end - start)
                if end > dl + T:
                    misses += 1
                last_end = end
                k += 1
                j += 1
                if wd.finished:
                    end_status = "safe state"
                    end_reason = wd.events[-1]["reason"] if wd.events else "safe state"
                    break
                if n_steps is not None and j >= n_steps:
                    break
        except KeyboardInterrupt:
            end_status, end_reason = "interrupted", "SIGINT (Ctrl-C)"
        except FmuCallError:
            end_status, end_reason = "error", "FMU call failed"
            raise
        finally:
            gc.enable()
            try:
                if injector is not None:
                    injector.flush()
                for _ in range(STOP_DATAGRAMS):
                    lsend(pack(seq, link.newest_seq, sch.seconds(pc()), STOPPED, send_buf))
                    seq += 1
            except Exception:  # the statistics matter more than the goodbye
                pass
            poll(pc())
            wall = (last_end - first_start) * 1e-9
            stats.update(
                {
                    "status": end_status,
                    "reason": end_reason,
                    "final_state": STATUS_NAMES.get(status, status) if end_status != "peer stopped" else "stopped",
                    "steps": j,
                    "fmu_steps": fmu_steps,
                    "sim_time_s": j * h,
                    "wall_s": wall,
                    "achieved_rate_hz": (j / wall) if wall > 0 and j > 1 else None,
                    "deadline_misses": misses,
                    "deadline_miss_pct": 100.0 * misses / j if j else None,
                    "step_time_us": percentiles(steptime),
                    "loop_jitter_us": percentiles(jitter),
                    "datagrams": {**link.counts(), "stale_periods": stale},
                    "injected": injector.counts() if injector is not None else None,
                    "safe_state_events": wd.events,
                    "alignment": {
                        "mode": "aligned to the peer" if follower else "leading",
                        "phase_error_us": link.aligner.error_ns(sch.epoch_ns) / 1e3 if link.aligner.theta_ns else None,
                        "corrections_us": [c / 1e3 for c in link.aligner.corrections[:20]],
                    },
                }
            )
            if controller and reference is not None:
                n = min(j, rec_rows)
                if pose_cols is None:
                    stats["tracking"] = {"axes": None, "reason": "the receive list lacks x_meas … z_meas"}
                else:
                    t = pose_times(peer_seq_rec[:n], running_rec[:n], h)
                    stats["tracking"] = tracking_errors(reference, t, recv_rec[:n][:, pose_cols], running_rec[:n])
            if trace is not None:
                cols = (
                    ["period", "step", "status", "peer_seq"]
                    + [f"recv.{s}" for s in signals.receive]
                    + [f"send.{s}" for s in signals.send]
                )
                rows = np.frombuffer(trace, dtype=np.float64).reshape(-1, len(cols))
                t = rows[:, 1:2] * h
                write_trace(cfg.record, cols[:2] + ["time_s"] + cols[2:], np.hstack([rows[:, :2], t, rows[:, 2:]]))


def run_bridge(cfg: BridgeConfig) -> dict[str, Any]:
    """Run one bridge (see :class:`Bridge`)."""
    return Bridge(cfg).run()
