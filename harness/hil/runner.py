"""``stage6dof hil serve --runner native``: one native FMU served by the C runner (docs/hil-realtime.md).

The Python bridge (:mod:`harness.hil.bridge`) and this one take the same options and
decide the same set-up (:meth:`Bridge._checks`, :meth:`Bridge._prepare`: the side, the
signal lists, the step, the run's length, the reference); then, instead of stepping the
FMU in this process, :class:`NativeBridge` writes the plan (:mod:`harness.hil.runner_plan`),
extracts the FMU and starts ``s6d_runner`` (``harness/hil/c/``): a C process with no
Python in it that loads the FMU's shared library itself, paces on absolute deadlines
(``clock_nanosleep(TIMER_ABSTIME)`` then a short spin, ``--spin-us``), optionally locks its
memory (``--mlock``) and asks for ``SCHED_FIFO`` (``--fifo PRIO``), measures the VM floor
(an empty loop at its rate, ``--floor-s``), and runs the §7 session with the Python
bridge's rules. This process waits (SIGINT ignored, SIGTERM passed on), then turns the
runner's counters and per-period rows into the bridge's statistics (the same JSON, plus
``jitter_histogram``, ``vm_floor`` and ``realtime``), the tracking error and the trace.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import threading
import zipfile
from array import array
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract

from ...controller.references import LeadingReference
from ..errors import HarnessError
from . import bridge as bridge_module
from .bridge import Bridge, BridgeConfig, _read_model, _Setup, bridge_section
from .datagram import HOLDING, STATUS_NAMES
from .limits import safe_limits
from .pacing import percentiles
from .records import Records
from .runner_build import ensure_runner
from .runner_plan import FmuView, StartValues, io_block, param_entries, write_plan, write_reference
from .sequence import RESYNC_AFTER, SEQ_WINDOW
from .signals import CONTROLLER
from .stats import write_json

__all__ = ["NativeOptions", "NativeBridge", "is_native_fmu", "HISTOGRAM_EDGES_US", "histogram"]

ROW_HEAD = 6  # period, step, status, peer_seq, jitter_ns, step_ns (harness/hil/c/s6d_session.h)
HISTOGRAM_EDGES_US = (0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)
PLATFORM_DIRS = {2: "linux64", 3: "x86_64-linux"}


class NativeOptions:
    """The runner's real-time options (``--spin-us``, ``--mlock``, ``--fifo``, ``--floor-s``)."""

    def __init__(self, spin_us: float = 50.0, mlock: bool = False, fifo: int = 0, floor_s: float = 1.0) -> None:
        if not (0 <= spin_us <= 1e6):
            raise HarnessError(f"--spin-us {spin_us!r} must be 0 … 1000000 µs")
        if not (0 <= fifo <= 99):
            raise HarnessError(f"--fifo {fifo!r} must be a SCHED_FIFO priority 1 … 99 (0: do not ask)")
        if not (0 <= floor_s <= 60):
            raise HarnessError(f"--floor-s {floor_s!r} must be 0 … 60 s")
        self.spin_us, self.mlock, self.fifo, self.floor_s = float(spin_us), bool(mlock), int(fifo), float(floor_s)


def is_native_fmu(fmu: Path) -> bool:
    """True for an FMU of compiled code (no pythonfmu slave inside): the native runner can serve it."""
    try:
        with zipfile.ZipFile(fmu) as z:
            return "resources/slavemodule.txt" not in z.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def histogram(values_ns: np.ndarray) -> dict[str, Any]:
    """Counts of loop jitter per bucket: edges in µs, the last bucket open (≥ the last edge)."""
    us = np.asarray(values_ns, dtype=float) * 1e-3
    edges = np.array([*HISTOGRAM_EDGES_US, np.inf])
    counts, _ = np.histogram(us, bins=edges)
    return {"edges_us": list(HISTOGRAM_EDGES_US), "counts": counts.astype(int).tolist()}


class NativeBridge(Bridge):
    """A :class:`Bridge` whose run phase is the C runner; :meth:`run` returns the statistics."""

    def __init__(self, cfg: BridgeConfig, options: NativeOptions | None = None) -> None:
        super().__init__(cfg)
        self.options = options or NativeOptions()

    def _prepare(self) -> _Setup:
        """The Python bridge's set-up (:meth:`Bridge._prepare`) on the FMU's scalar view, where an
        FMI 3.0 FMU's arrays read as the FMI 2.0 scalars (side, signal lists, parameters)."""
        cfg = self.cfg
        md = _read_model(Path(cfg.fmu))
        if not is_native_fmu(Path(cfg.fmu)):
            raise HarnessError(
                f"--fmu {cfg.fmu} is a Python FMU: the native runner serves compiled FMUs (--runner python)"
            )
        self._md, self.view = md, FmuView.of(md)
        original = bridge_module._read_model
        bridge_module._read_model = lambda fmu: self.view.model
        try:
            return Bridge._prepare(self)
        finally:
            bridge_module._read_model = original

    # --- the plan --------------------------------------------------------------------------
    def _plan(self, st: _Setup, work: Path, fmu_dir: Path) -> Path:
        cfg, view = self.cfg, self.view
        fake = StartValues(view)
        applied = self._set_parameters(fake, st.model, st.side, st.h)
        blocks = {"recv": io_block(view, st.signals.receive), "send": io_block(view, st.signals.send)}
        ramp: list[tuple[int, float, float]] = []
        entries: dict[str, Any] = {**self._binary(st, fmu_dir)}
        if st.side == CONTROLLER:
            from ...plant_model.conventions import POSE_REF

            limits = safe_limits(fake, st.model, st.signals.send, cfg.fmu)
            self.stats["bridge"]["safe_state"] = limits.as_dict()
            ramp = list(zip(limits.slots, limits.bias, limits.du, strict=True))
            blocks["ref"] = io_block(view, POSE_REF)
            rows = LeadingReference(st.reference, int(cfg.preview), st.h).sample_steps(st.n_steps)
            write_reference(work / "reference.f64", rows)
            entries["reference"] = work / "reference.f64"
        self.stats["bridge"]["parameters"] = applied
        entries |= self._entries(st, work)
        plan = work / "plan.txt"
        write_plan(plan, entries, blocks, param_entries(view, applied), ramp)
        return plan

    def _binary(self, st: _Setup, fmu_dir: Path) -> dict[str, Any]:
        v = self.view.fmi_version
        ident = self._md.coSimulation.modelIdentifier
        lib = fmu_dir / "binaries" / PLATFORM_DIRS[v] / f"{ident}.so"
        if not lib.is_file():
            raise HarnessError(f"--fmu {self.cfg.fmu}: no binary for this machine ({lib.relative_to(fmu_dir)})")
        res = fmu_dir / "resources"
        return {
            "fmi_version": v,
            "binary": lib,
            "model_identifier": ident,
            "token": self._md.guid or "",
            "resources": res.as_uri() if v == 2 else str(res) + "/",
        }

    def _entries(self, st: _Setup, work: Path) -> dict[str, Any]:
        cfg, opt = self.cfg, self.options
        inj = cfg.inject
        stop = st.n_steps * st.h if st.n_steps is not None else 0.0
        return {
            "controller": int(st.side == CONTROLLER),
            "step_ns": int(round(st.h * 1e9)),
            "step_s": float(st.h),
            "n_steps": -1 if st.n_steps is None else st.n_steps,
            "stop_defined": int(st.n_steps is not None),
            "stop_s": float(stop),
            "watchdog_periods": cfg.watchdog_periods,
            "hold_periods": st.hold,
            "follower": int(st.follower),
            "connect_timeout_s": float(cfg.connect_timeout_s),
            "start_after": cfg.start_after,
            "bind_host": st.bind[0],
            "bind_port": st.bind[1],
            "peer_host": st.peer[0],
            "peer_port": st.peer[1],
            "drop": float(inj.drop),
            "duplicate": float(inj.duplicate),
            "reorder": float(inj.reorder),
            "spike_rate": float(inj.spike_rate),
            "spike_periods": inj.spike_periods,
            "seed": int(cfg.seed) & (2**53 - 1),
            "spin_ns": int(opt.spin_us * 1e3),
            "cpu": -1 if cfg.cpu is None else int(cfg.cpu),
            "mlock": int(opt.mlock),
            "fifo_priority": opt.fifo,
            "floor_s": opt.floor_s,
            "warm_up": 50 if getattr(self._md.coSimulation, "canGetAndSetFMUstate", False) else 0,
            "window": SEQ_WINDOW,
            "resync_after": RESYNC_AFTER,
            "out_json": work / "result.json",
            "out_rows": work / "rows.f64",
            "out_floor": work / "floor.i64",
        }

    def _bridge_section(self, st: _Setup) -> dict[str, Any]:
        where = {"bind": f"{st.bind[0]}:{st.bind[1]}", "peer": f"{st.peer[0]}:{st.peer[1]}"}
        more = {"runner": "native", "fmi_version": f"{self.view.fmi_version}.0"}
        return bridge_section(st, self.cfg, self._md.guid, where, (SEQ_WINDOW, RESYNC_AFTER), **more)

    # --- the run ---------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Set up, start the runner, wait, read its results; raises :class:`HarnessError` like the bridge."""
        self._checks()
        st = self._prepare()
        self.stats = self._bridge_section(st)
        self._compose(st, *self._execute(st))
        if self.cfg.stats is not None:
            try:
                write_json(self.cfg.stats, self.stats)
            except OSError as exc:
                if self.stats["status"] != "error":
                    raise HarnessError(f"--stats {self.cfg.stats}: cannot write: {exc.strerror or exc}") from exc
        if self.stats["status"] == "error":
            raise HarnessError(self.stats["reason"])
        return self.stats

    def _execute(self, st: _Setup) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
        """Extract the FMU, write the plan, run the runner: its results, per-period rows, floor jitter."""
        runner = ensure_runner()
        with tempfile.TemporaryDirectory(prefix="s6d_runner_") as tmp:
            work = Path(tmp)
            fmu_dir = Path(extract(str(self.cfg.fmu), unzipdir=str(work / "fmu")))
            plan = self._plan(st, work, fmu_dir)
            self.stats["bridge"]["warm_up_steps"] = 50 if "warm_up 50" in plan.read_text() else 0
            rc, err = _launch(runner, plan)
            result_path = work / "result.json"
            if not result_path.is_file():
                raise HarnessError(f"the native runner exited {rc} without results: {' '.join(err.split())[-400:]}")
            result = json.loads(result_path.read_text())
            rows = np.fromfile(work / "rows.f64", dtype="<f8").reshape(-1, int(result["row_width"]))
            floor = np.fromfile(work / "floor.i64", dtype="<i8")
        return result, rows, floor

    # --- the statistics --------------------------------------------------------------------
    def _compose(self, st: _Setup, r: dict[str, Any], rows: np.ndarray, floor: np.ndarray) -> None:
        stats, h = self.stats, st.h
        rec = _records(st, rows, self.cfg.record is not None)
        timed = rows[rows[:, 4] >= 0] if rows.size else rows
        j = int(r["steps"])
        wall = (r["last_end_ns"] - r["first_start_ns"]) * 1e-9 if j else 0.0
        final = STATUS_NAMES[HOLDING] if not r["running"] else STATUS_NAMES.get(r["final_status"], r["final_status"])
        if r["status"] == "peer stopped":
            final = "stopped"
        misses = int(r["deadline_misses"])
        stats.update(
            {
                "status": r["status"],
                "reason": r["reason"],
                "error": r["reason"] if r["status"] == "error" else None,
                "final_state": final,
                "steps": j,
                "fmu_steps": int(r["fmu_steps"]),
                "sim_time_s": j * h,
                "wall_s": wall,
                "achieved_rate_hz": (j / wall) if wall > 0 and j > 1 else None,
                "deadline_misses": misses,
                "deadline_miss_pct": 100.0 * misses / j if j else None,
                "step_time_us": percentiles(timed[:, 5]),
                "loop_jitter_us": percentiles(timed[:, 4]),
                "jitter_histogram": histogram(timed[:, 4]),
                "vm_floor": _floor(floor, r, h),
                "realtime": r["realtime"],
                "datagrams": {**r["datagrams"], "stale_periods": int(r["stale_periods"])},
                "injected": r["injected"],
                "safe_state_events": r["safe_state_events"],
                "alignment": {
                    "mode": "aligned to the peer" if st.follower else "leading",
                    "phase_error_us": None if r["phase_error_ns"] is None else r["phase_error_ns"] / 1e3,
                    "corrections_us": [c / 1e3 for c in r["corrections_ns"]],
                },
            }
        )
        if r["connected"]:
            stats["connect"] = {
                "periods": int(r["connect_periods"]),
                "wall_s": int(r["connect_periods"]) * h,
                "peer_datagrams": int(r["connect_peer_datagrams"]),
            }
        if r["fmu_log"] is not None:
            stats["fmu_log"] = r["fmu_log"]
        if r["running"]:
            self._outputs_from(rec, st, j)

    def _outputs_from(self, rec: Records, st: _Setup, j: int) -> None:
        stats = self.stats
        if st.side == CONTROLLER and st.reference is not None:
            try:
                stats["tracking"] = rec.tracking(st.reference, j, st.h)
            except Exception as exc:  # as the Python bridge: a failure here is noted, not raised
                stats["tracking"] = {"axes": None, "reason": f"not computed: {exc}"}
        if self.cfg.record is not None:
            try:
                rec.write_trace(self.cfg.record, st.h)
            except OSError as exc:
                stats["record_error"] = f"--record {self.cfg.record}: cannot write: {exc.strerror or exc}"


def _records(st: _Setup, rows: np.ndarray, trace: bool) -> Records:
    """The runner's rows as the Python bridge's :class:`Records` (tracking, trace)."""
    n_recv, n_send = len(st.signals.receive), len(st.signals.send)
    n = st.n_steps if (st.side == CONTROLLER and st.n_steps is not None) else 0
    rec = Records(n, st.signals, trace)
    if rows.size:
        j = rows[:, 1].astype(np.int64)
        keep = j < n
        rec.recv[j[keep]] = rows[keep, ROW_HEAD : ROW_HEAD + n_recv]
        rec.running[j[keep]] = rows[keep, 2] == 0
        rec.peer_seq[j[keep]] = rows[keep, 3].astype(np.int64)
        if trace:
            cols = np.hstack([rows[:, 0:4], rows[:, ROW_HEAD : ROW_HEAD + n_recv + n_send]])
            rec.trace = array("d", cols.ravel().tolist())
    return rec


def _floor(floor: np.ndarray, r: dict[str, Any], h: float) -> dict[str, Any]:
    """The VM floor: an empty loop at the run's rate before the connect (misses, jitter)."""
    n = int(r["realtime"]["floor_periods"])
    misses = int(r["realtime"]["floor_misses"])
    return {
        "periods": n,
        "duration_s": n * h,
        "deadline_misses": misses,
        "deadline_miss_pct": 100.0 * misses / n if n else None,
        "loop_jitter_us": percentiles(floor),
        "jitter_histogram": histogram(floor),
    }


def _launch(runner: Path, plan: Path) -> tuple[int, str]:
    """Run the runner to its end: its stderr passed through (the ``running`` line), SIGTERM passed on."""
    proc = subprocess.Popen([str(runner), str(plan)], stderr=subprocess.PIPE, text=True)
    lines: list[str] = []

    def pump() -> None:
        for line in proc.stderr:
            lines.append(line)
            sys.stderr.write(line)
            sys.stderr.flush()

    t = threading.Thread(target=pump, daemon=True)
    t.start()
    old_int = signal.getsignal(signal.SIGINT)
    old_term = signal.getsignal(signal.SIGTERM)
    main = threading.current_thread() is threading.main_thread()
    if main:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the runner (same process group)
        signal.signal(signal.SIGTERM, lambda s, f: proc.send_signal(signal.SIGTERM))
    try:
        rc = proc.wait()
    finally:
        if main:
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
    t.join(timeout=5)
    return rc, "".join(lines)
