"""The master's components as wired buffers, and its stepping loop in Python (docs/interfaces.md §1).

A :class:`Wired` component holds its input buffer (filled from the sources' output
buffers and input functions of t_k, then one set of its Real inputs), its output buffer
(one get after its step) and its non-Real inputs (read and set one by one). Every call
goes through the instance protocol that the FMI 2.0 and FMI 3.0 instances share
(:mod:`harness.fmu_base`: ``arrays``, ``set_real``, ``do_step``, ``get_real``,
``get_int``), so one loop runs either version and any mix of them.

:func:`python_loop` is the readable reference of the master's docstring: Gauss-Seidel
in the system's order (pull, step, fetch per component) or Jacobi (every pull, every
step, every fetch), a row after every ``record_every``-th step, the progress bar,
``on_step`` and real-time pacing. The C loop (:mod:`harness.cosim_c`) makes the same
calls in the same order, and the tests hold it to this loop's rows bit for bit.
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Callable
from typing import Any

from .errors import FmuCallError

__all__ = ["Wired", "DiscreteFetch", "python_loop"]


class Wired:
    """One component's hot-path arrays: inputs with their sources, outputs fetched each step."""

    def __init__(self, inst: Any, in_vrs: list[int], out_vrs: list[int]) -> None:
        self.inst = inst
        self.in_vr, self.in_buf = inst.arrays(in_vrs)
        self.out_vr, self.out_buf = inst.arrays(out_vrs)
        self.sources: list[tuple[int, ctypes.Array, int]] = []  # (input slot, source buffer, source slot)
        self.functions: list[tuple[int, Callable[[float], float]]] = []  # (input slot, f(t_k))
        self.slow_inputs: list[tuple[str, int, Wired, str, int]] = []

    def pull(self, t: float) -> None:
        """Inputs from the sources' output buffers and the input functions of t, one set; then
        the non-Real inputs one by one."""
        buf = self.in_buf
        for i, src, j in self.sources:
            buf[i] = src[j]
        for i, f in self.functions:
            buf[i] = f(t)
        if len(buf):
            self.inst.set_real(self.in_vr, buf)
        for kind, vr, src, skind, svr in self.slow_inputs:
            self.inst.set_values(kind, [vr], src.inst.get_values(skind, [svr]))

    def step(self, t: float, h: float) -> None:
        self.inst.do_step(t, h)

    def fetch(self) -> None:
        if len(self.out_buf):
            self.inst.get_real(self.out_vr, self.out_buf)


class DiscreteFetch:
    """A recorded row's Integer (Enumeration) or Boolean outputs of one component: one get of
    that kind into their slice ``buf`` of the row's c_int buffer."""

    def __init__(self, inst: Any, kind: str, vrs: list[int], buf: ctypes.Array) -> None:
        self.inst, self.kind, self.buf = inst, kind, buf
        self.vr, _ = inst.arrays(vrs, ctypes.c_int)

    def __call__(self) -> None:
        self.inst.get_int(self.kind, self.vr, self.buf)


def _advance(order: list[Wired], jacobi: bool, t: float, h: float) -> None:
    """One step of every component: Gauss-Seidel (pull, step, fetch each) or Jacobi."""
    if jacobi:
        for w in order:
            w.pull(t)
        for w in order:
            w.step(t, h)
        for w in order:
            w.fetch()
        return
    for w in order:
        w.pull(t)
        w.step(t, h)
        w.fetch()


def python_loop(
    order: list[Wired],
    jacobi: bool,
    sample: Callable[[float], None],
    steps: tuple[int, float, float, int],
    bar: Any = None,
    on_step: Callable[[int, float], bool | None] | None = None,
    realtime: bool = False,
) -> tuple[int, float]:
    """Steps ``steps = (n_steps, t0, h, record_every)``; returns (steps done, wall seconds).

    A failure (or Ctrl-C) carries ``steps_done`` and ``wall_s`` on the exception.
    """
    n_steps, t0, h, every = steps
    wall_start = time.perf_counter()
    pace_ns = int(round(h * 1e9))
    start_ns = time.perf_counter_ns()
    k = 0
    try:
        for k in range(n_steps):
            t = t0 + k * h
            _advance(order, jacobi, t, h)
            if (k + 1) % every == 0:
                sample(t0 + (k + 1) * h)
            if bar is not None and k % 1000 == 999:
                bar.update(1000)
            if on_step is not None and on_step(k, t + h) is False:
                k += 1
                break
            if realtime:
                deadline = start_ns + (k + 1) * pace_ns
                while time.perf_counter_ns() < deadline:
                    pass
        else:
            k = n_steps
    except (FmuCallError, KeyboardInterrupt) as exc:
        exc.steps_done = k  # type: ignore[attr-defined]
        exc.wall_s = time.perf_counter() - wall_start  # type: ignore[attr-defined]
        raise
    return k, time.perf_counter() - wall_start
