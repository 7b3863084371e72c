"""``stage6dof hil play``: drive a real-time target with an excitation and record what it returns.

The target is the plant side of docs/interfaces.md §7 (it receives ``V_1 … V_6`` and sends
``x_meas … z_meas``): a real stage's real-time controller box, or ``stage6dof hil serve
--fmu StagePlant.fmu``. ``play`` takes the controller's place and leads (or, with
``align="peer"``, aligns its periods to the target's, :class:`~harness.hil.pacing.PhaseAligner`):

1. **connect**: ``holding`` datagrams (status 1) with the bias every period until
   ``start_after`` valid datagrams came from the target, then one ``running`` datagram;
2. **play**: a ramp from the bias to the excitation's first row, the excitation, a ramp back
   to the bias (each ramp moving every leg by at most the slew margin of
   :mod:`plant_model.excitation` per period); per period k the row is sent and the newest
   pose received before period k started is recorded beside it;
3. **end**: three ``stopped`` datagrams. If the target falls silent for ``watchdog_periods``
   the voltages ramp back to the bias (status 2) and the run ends in the safe state;
   Ctrl-C does the same.

The recording (``out``) is a data set for ``stage6dof model fit``: ``time, V_1 … V_6,
x_meas … z_meas`` (SI), row k the voltages sent in period k and the newest pose received by
then, so the link's delay (one or two periods) shows up as the fit's input delay. Periods in
which no new datagram came repeat the last pose; their count is in the statistics.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...plant_model.conventions import POSE_MEAS, VOLTAGES
from ...plant_model.excitation import SLEW_MARGIN, load_excitation_csv
from ...plant_model.parameters import load_parameters
from ...plant_model.recordfile import DataFileError
from ..errors import HarnessError
from .bridge import STEP_RANGE_S
from .datagram import HOLDING, RAMPING, RUNNING, STOPPED, Codec
from .link import Link
from .pacing import Schedule, percentiles
from .stats import write_json, write_trace
from .verdict import RAIL_FRACTION
from .watchdog import Ramp

__all__ = ["PlayConfig", "play", "DEFAULT_BIND"]

DEFAULT_BIND = ("127.0.0.1", 50001)  # the controller side's port: a plant bridge sends there by default
STOP_DATAGRAMS = 3


@dataclass
class PlayConfig:
    """Everything ``stage6dof hil play`` takes."""

    excitation: Path
    peer: tuple[str, int]
    out: Path
    bind: tuple[str, int] = DEFAULT_BIND
    params: Path | None = None
    stats: Path | None = None
    connect_timeout_s: float = 30.0
    start_after: int = 200
    watchdog_periods: int = 100
    align: str = "lead"


def _ramp(start: np.ndarray, end: np.ndarray, dmax: np.ndarray) -> np.ndarray:
    """Rows from ``start`` (excluded) to ``end`` (included), each leg moving by at most ``dmax``."""
    n = int(np.ceil(np.max(np.abs(end - start) / dmax))) if np.any(end != start) else 0
    if n == 0:
        return np.zeros((0, 6))
    frac = np.arange(1, n + 1)[:, None] / n
    return start[None, :] + frac * (end - start)[None, :]


def _sequence(cfg: PlayConfig) -> tuple[np.ndarray, float, np.ndarray, float]:
    """(rows to send, period, per-leg ramp step, bias)."""
    params = load_parameters(cfg.params)
    v = params.value_dict()
    try:
        exc = load_excitation_csv(cfg.excitation, params)
    except DataFileError as err:
        raise HarnessError(str(err)) from err
    h = exc.sample_time
    lo, hi = STEP_RANGE_S
    if not lo <= h <= hi:
        raise HarnessError(
            f"{cfg.excitation}: a sample time of {h!r} s is outside {lo:g} … {hi:g} s: not a period hil play can pace"
        )
    dmax = SLEW_MARGIN * np.array([v["slew_rate_in"]] * 3 + [v["slew_rate_out"]] * 3) * h
    bias = np.full(6, v["V_bias"])
    rows = np.vstack([bias, _ramp(bias, exc.volts[0], dmax), exc.volts, _ramp(exc.volts[-1], bias, dmax)])
    return rows, h, dmax, float(v["V_bias"])


class _Player:
    """The run of :func:`play` (one object: the link, the schedule, the records)."""

    def __init__(self, cfg: PlayConfig, rows: np.ndarray, h: float, dmax: np.ndarray, bias: float) -> None:
        self.cfg, self.rows, self.h, self.bias = cfg, rows, h, bias
        self.schedule = Schedule(h)
        self.codec = Codec(6, 6)
        self.link = Link(cfg.bind, cfg.peer, self.codec, self.schedule)
        self.ramp = Ramp(range(6), bias, dmax.tolist())
        self.seq = 0
        self.k = 0
        self.sent = np.zeros((0, 6))
        self.pose = np.zeros((0, 6))
        self.peer_seq = np.zeros(0, dtype=np.int64)
        self.jitter: list[int] = []
        self.run_from = 0
        self.stale = 0
        self.events: list[dict[str, Any]] = []

    def wait(self) -> int:
        """Spin (polling the socket) until period k starts; its start time (ns)."""
        deadline = self.schedule.deadline(self.k)
        now = time.perf_counter_ns()
        while now < deadline:
            self.link.poll(now)
            now = time.perf_counter_ns()
        self.link.poll(now, now - deadline < 50_000)
        self.jitter.append(now - deadline)
        return now

    def send(self, status: int, values) -> None:
        t = self.schedule.seconds(time.perf_counter_ns())
        self.link.send(self.codec.pack(self.seq, self.link.newest_seq, t, status, values))
        self.seq += 1

    def connect(self) -> None:
        cfg, link = self.cfg, self.link
        link.discard_backlog()
        self.schedule.epoch_ns = time.perf_counter_ns()
        end = self.schedule.epoch_ns + int(cfg.connect_timeout_s * 1e9)
        bias = [self.bias] * 6
        aligned = 0
        while link.received < cfg.start_after:
            now = self.wait()
            if cfg.align == "peer" and link.align_blocks_done > aligned:
                aligned = link.align_blocks_done
                self.schedule.shift(link.aligner.correction(self.schedule.epoch_ns))
            if now > end:
                raise HarnessError(
                    f"no {'' if link.linked else 'valid '}datagrams from the target {link.peer_text} within "
                    f"{cfg.connect_timeout_s:g} s ({link.received} of {cfg.start_after} received; listening on "
                    f"{link.bound[0]}:{link.bound[1]})"
                )
            self.send(HOLDING, bias)
            self.k += 1
        self.send(RUNNING, bias)  # the announcement: running from the next period on
        self.k += 1

    def run(self) -> str:
        """Send every row; the end status (completed, safe state, interrupted)."""
        n = len(self.rows)
        sent, pose, peer = np.empty((n, 6)), np.empty((n, 6)), np.empty(n, dtype=np.int64)
        last_fresh, silent, done, status = self.link.fresh, 0, 0, "completed"
        self.run_from = len(self.jitter)  # the run's periods in the jitter list (after the connect phase)
        try:
            while done < n:
                self.wait()
                fresh = self.link.fresh != last_fresh
                last_fresh = self.link.fresh
                silent = 0 if fresh else silent + 1
                self.stale += not fresh
                newest = self.link.newest
                pose[done] = newest[7:13] if newest is not None else 0.0
                peer[done] = self.link.newest_seq
                sent[done] = self.rows[done]
                self.send(RUNNING, self.rows[done])
                self.k += 1
                done += 1
                if newest is not None and newest[5] == STOPPED:
                    status = self._safe(done, "the target reported stopped")
                    break
                if silent >= self.cfg.watchdog_periods:
                    status = self._safe(done, f"no datagram from the target for {silent} periods")
                    break
        except KeyboardInterrupt:
            status = self._safe(done, "SIGINT (Ctrl-C)", interrupted=True)
        self.sent, self.pose, self.peer_seq = sent[:done], pose[:done], peer[:done]
        return status

    def _safe(self, done: int, reason: str, interrupted: bool = False) -> str:
        """Ramp from the last row sent to the bias (status ramping), recording nothing more."""
        self.events.append({"row": done, "event": "ramp to bias", "reason": reason})
        buf = list(self.rows[max(done - 1, 0)])
        while not self.ramp.advance(buf):
            self.wait()
            self.send(RAMPING, buf)
            self.k += 1
        return "interrupted" if interrupted else "safe state"

    def stop(self) -> None:
        for _ in range(STOP_DATAGRAMS):
            self.send(STOPPED, [self.bias] * 6)


def _saturated_rows(cfg: PlayConfig, sent: np.ndarray) -> int:
    """Rows sending a leg voltage at a rail (:data:`harness.hil.verdict.RAIL_FRACTION` of the range)."""
    a = load_parameters(cfg.params).actuator
    tol = RAIL_FRACTION * (a.V_max - a.V_min)
    return int(np.any((sent <= a.V_min + tol) | (sent >= a.V_max - tol), axis=1).sum())


def _write(cfg: PlayConfig, player: _Player, status: str) -> dict[str, Any]:
    h = player.h
    n = len(player.sent)
    table = np.hstack([(np.arange(n) * h)[:, None], player.sent, player.pose])
    write_trace(cfg.out, ["time", *VOLTAGES, *POSE_MEAS], table)
    stats = {
        "status": status,
        "excitation": str(cfg.excitation),
        "out": str(cfg.out),
        "peer": player.link.peer_text,
        "bind": f"{player.link.bound[0]}:{player.link.bound[1]}",
        "step_s": h,
        "rows": n,
        "rows_planned": len(player.rows),
        "stale_periods": player.stale,
        "deadline_misses": sum(1 for j in player.jitter[player.run_from : player.run_from + n] if j > h * 1e9),
        "saturated_rows": _saturated_rows(cfg, player.sent),
        "datagrams": player.link.counts(),
        "loop_jitter_us": percentiles(player.jitter),
        "events": player.events,
    }
    if cfg.stats is not None:
        write_json(cfg.stats, stats)
    return stats


MAX_CONNECT_TIMEOUT_S = 86400.0  # a day (docs/limits.md §5)
MAX_START_AFTER = 10**7  # datagrams (~17 min at 10 kHz)
_ANY_HOSTS = ("", "0.0.0.0", "::")
_LOOPBACK = ("127.0.0.1", "localhost", "::1")


def _same_endpoint(a: tuple[str, int], b: tuple[str, int]) -> bool:
    """Whether a datagram sent to ``b`` comes back to a socket bound to ``a`` (the same port, and
    the same host, a loopback pair or a bind to every interface)."""
    if a[1] != b[1]:
        return False
    hosts = {a[0], b[0]}
    return len(hosts) == 1 or bool(hosts & set(_ANY_HOSTS)) or hosts <= set(_LOOPBACK)


def _check_arguments(cfg: PlayConfig) -> None:
    """Every number finite and in range, the peer not this socket itself (docs/limits.md §5)."""
    t = cfg.connect_timeout_s
    if not (math.isfinite(t) and 0 < t <= MAX_CONNECT_TIMEOUT_S):
        raise HarnessError(f"--connect-timeout {t!r} must be a finite value in (0, {MAX_CONNECT_TIMEOUT_S:g}] s")
    if not 0 <= cfg.start_after <= MAX_START_AFTER:
        raise HarnessError(f"--start-after {cfg.start_after} must lie in 0 … {MAX_START_AFTER} datagrams")
    if _same_endpoint(cfg.bind, cfg.peer):
        raise HarnessError(
            f"--bind {cfg.bind[0]}:{cfg.bind[1]} and --peer {cfg.peer[0]}:{cfg.peer[1]} are the same socket: "
            "hil play would record its own volts as the pose"
        )


def play(cfg: PlayConfig) -> dict[str, Any]:
    """Run ``stage6dof hil play`` (module docstring); returns the statistics (also to ``cfg.stats``)."""
    if cfg.align not in ("lead", "peer"):
        raise HarnessError(f"--align {cfg.align!r} is not one of lead, peer")
    if cfg.watchdog_periods < 1:
        raise HarnessError(f"--watchdog-periods {cfg.watchdog_periods} must be >= 1")
    _check_arguments(cfg)
    rows, h, dmax, bias = _sequence(cfg)
    player = _Player(cfg, rows, h, dmax, bias)
    status = "error"
    gc.collect()
    gc.disable()
    try:
        player.connect()
        status = player.run()
    finally:
        gc.enable()
        try:
            player.stop()
        finally:
            player.link.close()
    return _write(cfg, player, status)
