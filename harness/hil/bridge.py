"""The HIL bridge: one FMU paced in real time against a remote peer over UDP (docs/interfaces.md §7).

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
    stop; recovery during the hold only), SIGTERM or Ctrl-C, or an error in the loop
    (the safe-state path of :meth:`Session.fail`, status ``error``): the bridge sends
    three ``stopped`` datagrams and writes the statistics (:mod:`harness.hil.stats`).

The phases are :class:`~harness.hil.session.Session`; this module checks the options,
loads and initialises the FMU, and turns every failure into one line (a
:class:`HarnessError`, exit 2) and a statistics file whose ``status`` says ``error`` with
the reason. The safe-state limits come from the FMU (:mod:`harness.hil.limits`).

``gc.disable()`` during the loop; no SCHED_FIFO (docs/toolchain.md §8).
"""

from __future__ import annotations

import gc
import math
import os
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from ...controller.catalogue import scenario_reference
from ...controller.defaults import DMPCDefaults
from ...controller.reference_csv import load_reference_csv
from ...controller.references import LeadingReference, Reference
from ...plant_model.parameters import load_parameters
from ..errors import FmuCallError, HarnessError
from ..fmu_base import InstanceBase
from ..instances import open_instance, scalar_model
from .datagram import Codec
from .inject import InjectSpec
from .limits import safe_limits
from .link import Link
from .pacing import Schedule
from .session import Session, SessionPlan, describe
from .signals import CONTROLLER, PLANT, SignalLists, detect_side, load_signals
from .stats import write_json

__all__ = ["BridgeConfig", "Bridge", "DEFAULT_PORTS", "run_bridge"]

DEFAULT_PORTS = {CONTROLLER: 50001, PLANT: 50002}  # each side binds its own and sends to the other's
PLANT_HOLD_PERIODS = 10_000
WARM_UP_STEPS = 50
STEP_RANGE_S = (1e-6, 1.0)  # a period the spin schedule can pace (pacing.Schedule: >= 1 µs)
MAX_CONTROLLER_STEPS = 10_000_000  # per-step records are preallocated: 1000 s at 10 kHz, ~1.2 GB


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


@dataclass
class _Setup:
    """What :meth:`Bridge._prepare` found: the FMU's side and signals, the step, the run's length."""

    model: Any
    side: str
    signals: SignalLists
    h: float
    duration: float | None
    n_steps: int | None
    hold: int
    follower: bool
    reference: Reference | None
    bind: tuple[str, int]
    peer: tuple[str, int]


def _finite_positive(option: str, value: float | None, unit: str = "s") -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise HarnessError(f"{option} {value!r} must be a finite value > 0 {unit}")


def _check_step(h: float, origin: str) -> None:
    lo, hi = STEP_RANGE_S
    if not (math.isfinite(h) and lo <= h <= hi):
        raise HarnessError(f"{origin} {h!r} s is outside {lo:g} … {hi:g} s: not a period this bridge can pace")


def _read_model(fmu: Path) -> Any:
    """The FMU's model description, or one line saying why ``fmu`` is not a co-simulation FMU."""
    try:
        model = read_model_description(str(fmu))
    except Exception as exc:  # not a zip, no modelDescription.xml, bad XML: fmpy raises many kinds
        raise HarnessError(f"--fmu {fmu}: not a readable FMU: {describe(exc, where=False)}") from exc
    if getattr(model, "coSimulation", None) is None:
        raise HarnessError(f"--fmu {fmu}: not a co-simulation FMU (the bridge steps it with fmi2DoStep)")
    try:
        return scalar_model(model)  # FMI 2.0 or 3.0: the scalars the instance wires
    except ValueError as exc:
        raise HarnessError(f"--fmu {fmu}: {exc}") from None


class Bridge:
    """Set up with :class:`BridgeConfig`; :meth:`run` returns the statistics (also written to ``stats``)."""

    def __init__(self, cfg: BridgeConfig) -> None:
        self.cfg = cfg
        self._session: Session | None = None
        self.stats: dict[str, Any] = {}

    # --- set-up ------------------------------------------------------------------------
    def _checks(self) -> None:
        cfg = self.cfg
        if cfg.align not in ("auto", "peer", "none"):
            raise HarnessError(f"--align {cfg.align!r} is not one of auto, peer, none")
        _finite_positive("--duration", cfg.duration_s)
        if cfg.step_s is not None:
            _check_step(cfg.step_s, "--step")
        _finite_positive("--connect-timeout", cfg.connect_timeout_s)
        if cfg.watchdog_periods < 1:
            raise HarnessError(f"--watchdog-periods {cfg.watchdog_periods} must be >= 1")
        if cfg.hold_periods is not None and cfg.hold_periods < 0:
            raise HarnessError(f"--hold-periods {cfg.hold_periods} must be >= 0")
        if cfg.preview < 0:
            raise HarnessError(f"--preview {cfg.preview} must be >= 0")
        if cfg.start_after < 0:
            raise HarnessError(f"--start-after {cfg.start_after} must be >= 0")
        if not Path(cfg.fmu).is_file():
            raise HarnessError(f"--fmu {cfg.fmu}: no such file (build the FMUs with `stage6dof build`)")
        if cfg.cpu is not None:
            try:
                os.sched_setaffinity(0, {int(cfg.cpu)})
            except (OSError, ValueError, OverflowError) as exc:
                raise HarnessError(f"--cpu {cfg.cpu}: cannot pin the bridge: {describe(exc, where=False)}") from exc

    def _prepare(self) -> _Setup:
        cfg = self.cfg
        model = _read_model(Path(cfg.fmu))
        side = detect_side(model, cfg.fmu)
        signals = load_signals(cfg.signals, side, model, cfg.fmu)
        params = load_parameters()
        h = self._step(model, DMPCDefaults.of(params).sample_time)
        other = PLANT if side == CONTROLLER else CONTROLLER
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
        if side == CONTROLLER and n_steps > MAX_CONTROLLER_STEPS:
            raise HarnessError(
                f"--duration {duration:g} s is {n_steps} steps of {h:g} s; the controller side records every "
                f"step and takes at most {MAX_CONTROLLER_STEPS} ({MAX_CONTROLLER_STEPS * h:g} s)"
            )
        hold = (
            cfg.hold_periods
            if cfg.hold_periods is not None
            else (cfg.watchdog_periods if side == CONTROLLER else PLANT_HOLD_PERIODS)
        )
        return _Setup(
            model=model,
            side=side,
            signals=signals,
            h=h,
            duration=duration,
            n_steps=n_steps,
            hold=hold,
            follower=cfg.align == "peer" or (cfg.align == "auto" and side == PLANT),
            reference=reference,
            bind=cfg.bind or ("127.0.0.1", DEFAULT_PORTS[side]),
            peer=cfg.peer or ("127.0.0.1", DEFAULT_PORTS[other]),
        )

    def _step(self, model: Any, file_step: float) -> float:
        """--step, else the FMU's ``sample_time`` start value, else the parameter file's (plant)."""
        if self.cfg.step_s is not None:
            return float(self.cfg.step_s)
        var = next((v for v in model.modelVariables if v.name == "sample_time"), None)
        if var is not None and var.causality == "parameter" and var.start not in (None, ""):
            try:
                h = float(var.start)
            except ValueError:
                raise HarnessError(f"{self.cfg.fmu}: sample_time start {var.start!r} is not a number") from None
            _check_step(h, f"{self.cfg.fmu}: sample_time")
            return h
        return float(file_step)

    def _set_parameters(self, inst: InstanceBase, model: Any, side: str, h: float) -> dict[str, Any]:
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

    def _bridge_stats(self, st: _Setup, link: Link) -> dict[str, Any]:
        where = {"bind": f"{link.bound[0]}:{link.bound[1]}", "peer": link.peer_text}
        return bridge_section(st, self.cfg, st.model.guid, where, (link.seq.window, link.seq.resync_after))

    def _start_fmu(self, inst: InstanceBase, st: _Setup, link: Link) -> Session:
        """Parameters, initialisation, warm-up, safe-state limits: the session, ready to connect."""
        cfg, bridge = self.cfg, self.stats["bridge"]
        bridge["parameters"] = self._set_parameters(inst, st.model, st.side, st.h)
        inst.setup(0.0, None if st.n_steps is None else st.n_steps * st.h)
        inst.enter_initialization()
        inst.exit_initialization()
        bridge["warm_up_steps"] = self._warm_up(inst, st.model, st.h)
        limits = rows = None
        if st.side == CONTROLLER:
            limits = safe_limits(inst, st.model, st.signals.send, cfg.fmu)
            bridge["safe_state"] = limits.as_dict()
            rows = LeadingReference(st.reference, int(cfg.preview), st.h).sample_steps(st.n_steps)
        plan = SessionPlan(
            side=st.side,
            step_s=st.h,
            n_steps=st.n_steps,
            watchdog_periods=cfg.watchdog_periods,
            hold_periods=st.hold,
            follower=st.follower,
            connect_timeout_s=cfg.connect_timeout_s,
            start_after=cfg.start_after,
            reference_rows=rows,
            limits=limits,
            inject=cfg.inject,
            seed=cfg.seed,
            record=cfg.record is not None,
            on_running=cfg.on_running,
        )
        return Session(inst, st.model, link, st.signals, plan)

    # --- the run ------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Set up, connect, run; the statistics. Raises :class:`HarnessError` (one line) on a failure
        before the run phase; a failure during it ends in the safe state and status ``error``."""
        cfg = self.cfg
        self._checks()
        st = self._prepare()
        link = Link(st.bind, st.peer, Codec(len(st.signals.send), len(st.signals.receive)), Schedule(st.h))
        self.stats = self._bridge_stats(st, link)
        inst: InstanceBase | None = None
        error: Exception | None = None
        interrupted = False
        old_term = None
        try:
            inst = open_instance(st.side, cfg.fmu, st.model)
            self._session = session = self._start_fmu(inst, st, link)
            if threading.current_thread() is threading.main_thread():
                old_term = signal.signal(signal.SIGTERM, self._on_sigterm)
            session.connect()
            session.run()
        except KeyboardInterrupt:
            interrupted = True
            raise
        except Exception as exc:
            error = exc
        finally:
            gc.enable()
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
            self._close(inst, link, st, error, interrupted)
        if error is not None:
            raise HarnessError(describe(error)) from error
        return self.stats

    def _close(
        self, inst: InstanceBase | None, link: Link, st: _Setup, error: Exception | None, interrupted: bool
    ) -> None:
        """Final statistics, FMU and socket released, the statistics file written."""
        stats, session = self.stats, self._session
        if session is not None:
            session.finish()
            stats.update(session.stats())
            if session.running:
                self._outputs(session, st)
        if error is not None:
            stats["status"], stats["reason"] = "error", describe(error)
            stats["error"] = stats["reason"]
            if isinstance(error, FmuCallError):
                stats["fmu_log"] = list(error.log)[-20:]
        elif interrupted and not (session is not None and session.running):
            stats["status"], stats["reason"] = "interrupted", "SIGINT (Ctrl-C) before the run started"
        if inst is not None:
            try:
                if stats.get("status") != "error":
                    inst.terminate()
            except FmuCallError:
                pass
            inst.close()
        link.close()
        if self.cfg.stats is not None:
            try:
                write_json(self.cfg.stats, stats)
            except OSError as exc:
                if error is None:
                    raise HarnessError(f"--stats {self.cfg.stats}: cannot write: {exc.strerror or exc}") from exc

    def _outputs(self, session: Session, st: _Setup) -> None:
        """Tracking (controller side) and the ``--record`` trace; a failure here is noted, not raised."""
        stats = self.stats
        try:
            if st.side == CONTROLLER and st.reference is not None:
                stats["tracking"] = session.tracking(st.reference)
        except Exception as exc:
            stats["tracking"] = {"axes": None, "reason": f"not computed: {describe(exc)}"}
        if self.cfg.record is not None:
            try:
                session.write_trace(self.cfg.record)
            except OSError as exc:
                stats["record_error"] = f"--record {self.cfg.record}: cannot write: {exc.strerror or exc}"

    @staticmethod
    def _warm_up(inst: InstanceBase, model: Any, h: float, steps: int = WARM_UP_STEPS) -> int:
        """A few doSteps on the initial inputs, then the FMU state restored (fmi2Get/SetFMUstate).

        The first doStep of a Python FMU costs milliseconds (first calls, allocations); the
        run's step 0 must not. Skipped (0) when the FMU cannot get and set its state.
        """
        if not getattr(model.coSimulation, "canGetAndSetFMUstate", False):
            return 0
        state = inst.get_state()
        try:
            for k in range(steps):
                inst.do_step(k * h, h)
        finally:
            inst.set_state(state)
            inst.free_state(state)
        inst.time = 0.0
        return steps

    def _on_sigterm(self, signum: int, frame: Any) -> None:
        if self._session is not None:
            self._session.stop_reason = "SIGTERM"


def run_bridge(cfg: BridgeConfig) -> dict[str, Any]:
    """Run one bridge (see :class:`Bridge`)."""
    return Bridge(cfg).run()


def bridge_section(
    st: _Setup, cfg: BridgeConfig, guid: str, where: dict[str, str], window: tuple[int, int], **more: Any
) -> dict[str, Any]:
    """The statistics file's start, the same for both runners (docs/hil.md §6): the bridge's set-up
    (``more`` first: what only one runner reports), status ``error`` until the run says otherwise."""
    return {
        "bridge": {
            **more,
            "side": st.side,
            "fmu": str(cfg.fmu),
            "guid": guid,
            **where,
            "step_s": st.h,
            "align": "peer" if st.follower else "lead",
            "signals": {"receive": list(st.signals.receive), "send": list(st.signals.send)},
            "watchdog_periods": cfg.watchdog_periods,
            "watchdog_s": cfg.watchdog_periods * st.h,
            "hold_periods": st.hold,
            "duration_s": st.duration,
            "protocol_version": 1,
            "sequence_window": window[0],
            "resync_after": window[1],
            "reference": st.reference.name if st.reference is not None else None,
            "preview_samples": cfg.preview if st.side == CONTROLLER else None,
        },
        "status": "error",
        "reason": None,
        "error": None,
    }
