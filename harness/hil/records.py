"""What a HIL session records per period: timing, the values held, the trace (docs/interfaces.md §7).

:class:`Records` preallocates the controller side's per-step arrays (pose received,
running flag, the peer datagram held) for the tracking error, and grows the timing
arrays (loop jitter, step time, ns) and the optional ``--record`` trace as it goes.
:meth:`Records.summary` turns them into the statistics of :mod:`harness.hil.stats`.
"""

from __future__ import annotations

import ctypes
from array import array
from pathlib import Path
from typing import Any

import numpy as np

from ...plant_model.conventions import POSE_MEAS
from .datagram import RUNNING
from .pacing import percentiles
from .signals import SignalLists
from .stats import pose_times, tracking_errors, write_trace

__all__ = ["Records"]


class Records:
    """Per-period records of one session; ``rows`` steps preallocated (0: none, plant side)."""

    def __init__(self, rows: int, signals: SignalLists, trace: bool) -> None:
        self.signals = signals
        n_recv = len(signals.receive)
        self.rows = rows
        self.recv = np.zeros((rows, n_recv))
        self.running = np.zeros(rows, dtype=bool)
        self.peer_seq = np.full(rows, -1, dtype=np.int64)  # the newest peer datagram each period
        self._rb = 8 * n_recv
        self._recv_ptr = self.recv.ctypes.data
        self._memmove = ctypes.memmove
        self.trace = array("d") if trace else None
        self.jitter = array("q")
        self.steptime = array("q")
        self.pose_cols = (
            [signals.receive.index(n) for n in POSE_MEAS] if all(n in signals.receive for n in POSE_MEAS) else None
        )

    def period(self, j: int, k: int, status: int, peer_seq: int, recv_buf: Any, send_buf: Any) -> None:
        """The values held in period ``k`` (run step ``j``)."""
        if j < self.rows:
            self._memmove(self._recv_ptr + j * self._rb, recv_buf, self._rb)
            self.running[j] = status == RUNNING
            self.peer_seq[j] = peer_seq
        tr = self.trace
        if tr is not None:
            tr.extend((k, j, status, peer_seq))
            tr.extend(recv_buf)
            tr.extend(send_buf)

    def timing(self) -> dict[str, Any]:
        return {"step_time_us": percentiles(self.steptime), "loop_jitter_us": percentiles(self.jitter)}

    def tracking(self, reference: Any, steps: int, h: float) -> dict[str, Any]:
        """Controller side: the local reference against the poses received (:func:`tracking_errors`)."""
        n = min(steps, self.rows)
        if self.pose_cols is None:
            return {"axes": None, "reason": "the receive list lacks x_meas … z_meas"}
        t = pose_times(self.peer_seq[:n], self.running[:n], h)
        return tracking_errors(reference, t, self.recv[:n][:, self.pose_cols], self.running[:n])

    def write_trace(self, path: str | Path, h: float) -> None:
        """The ``--record`` CSV: period, step, time_s, status, peer_seq, recv.*, send.*."""
        if self.trace is None:
            return
        sig = self.signals
        cols = ["period", "step", "status", "peer_seq"] + [f"recv.{s}" for s in sig.receive]
        cols += [f"send.{s}" for s in sig.send]
        rows = np.frombuffer(self.trace, dtype=np.float64).reshape(-1, len(cols))
        t = rows[:, 1:2] * h
        write_trace(path, cols[:2] + ["time_s"] + cols[2:], np.hstack([rows[:, :2], t, rows[:, 2:]]))
