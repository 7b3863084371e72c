"""The master's components as wired buffers, and its stepping loop in Python (INTERFACES.md §1).

A :class:`Wired` component holds its input buffer (filled from the sources' output
buffers and input functions of t_k, then one fmi2SetReal), its output buffer (one
fmi2GetReal after its step) and its non-Real inputs (read and set one by one through
fmpy). :func:`wired` picks :class:`FastWired` for an FMI 2.0 :class:`FmuInstance`: the
same calls in the same order through ctypes function objects without argtypes, every
argument built once (component, counts, arrays; the step's time in one ``c_double``),
~0.4 µs a call instead of ~0.9 µs.

:func:`python_loop` is the loop of the master's docstring: Gauss-Seidel in the system's
order (pull, step, fetch per component) or Jacobi (every pull, every step, every fetch),
a row after every ``record_every``-th step, the progress bar, ``on_step`` and real-time
pacing. The C loop (:mod:`harness.cosim_c`) reproduces it call for call.
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Callable
from ctypes import c_double, c_size_t
from typing import Any

from .errors import FmuCallError
from .fmu_instance import FmuInstance

__all__ = ["Wired", "FastWired", "DiscreteFetch", "wired", "python_loop"]


class Wired:
    """One component's hot-path arrays: inputs with their sources, outputs fetched each step."""

    def __init__(self, inst: Any, in_vrs: list[int], out_vrs: list[int], h: float) -> None:
        self.inst = inst
        self.in_vr, self.in_buf = inst.arrays(in_vrs)
        self.out_vr, self.out_buf = inst.arrays(out_vrs)
        self.sources: list[tuple[int, ctypes.Array, int]] = []  # (input slot, source buffer, source slot)
        self.functions: list[tuple[int, Callable[[float], float]]] = []  # (input slot, f(t_k))
        self.slow_inputs: list[tuple[str, int, Wired, str, int]] = []

    def copy_inputs(self, t: float) -> None:
        """The input buffer from the sources' output buffers and the input functions of t."""
        buf = self.in_buf
        for i, src, j in self.sources:
            buf[i] = src[j]
        for i, f in self.functions:
            buf[i] = f(t)

    def pull_slow(self) -> None:
        for kind, vr, src, skind, svr in self.slow_inputs:
            self.inst.set_values(kind, [vr], src.inst.get_values(skind, [svr]))

    def pull(self, t: float) -> None:
        """Inputs from the sources' output buffers (and input functions of t), one fmi2SetReal."""
        self.copy_inputs(t)
        if len(self.in_buf):
            self.inst.set_real(self.in_vr, self.in_buf)
        if self.slow_inputs:
            self.pull_slow()

    def step(self, t: float, h: float) -> None:
        self.inst.do_step(t, h)

    def fetch(self) -> None:
        if len(self.out_buf):
            self.inst.get_real(self.out_vr, self.out_buf)


class FastWired(Wired):
    """:class:`Wired` for an FMI 2.0 :class:`FmuInstance`: raw ctypes calls on prebuilt arguments."""

    def __init__(self, inst: FmuInstance, in_vrs: list[int], out_vrs: list[int], h: float) -> None:
        super().__init__(inst, in_vrs, out_vrs, h)
        self.handle = inst.handle
        self.n_in, self.n_out = c_size_t(len(in_vrs)), c_size_t(len(out_vrs))
        self._set_real = inst.raw["fmi2SetReal"]
        self._get_real = inst.raw["fmi2GetReal"]
        self._do_step = inst.raw["fmi2DoStep"]
        self._t, self._h = c_double(), c_double(h)

    def hot(self) -> tuple:
        """What :func:`_inlined` unpacks: the instance, the copies, the three calls and their arguments
        (a count of None: no such call, as ``len(buf) == 0`` skips it in :class:`Wired`)."""
        n_in = self.n_in if self.n_in.value else None
        n_out = self.n_out if self.n_out.value else None
        return (
            self.inst, self.sources, self.in_buf, self._set_real, self.handle, self.in_vr, n_in,
            self._do_step, self._t, self._h, self._get_real, self.out_vr, n_out, self.out_buf,
        )  # fmt: skip

    def pull(self, t: float) -> None:
        buf = self.in_buf
        for i, src, j in self.sources:
            buf[i] = src[j]
        for i, f in self.functions:
            buf[i] = f(t)
        if self.n_in.value:
            st = self._set_real(self.handle, self.in_vr, self.n_in, buf)
            if st > 1:
                raise self.inst.failure("fmi2SetReal", st)
        if self.slow_inputs:
            self.pull_slow()

    def step(self, t: float, h: float) -> None:
        """fmi2DoStep(t, h) as :meth:`FmuInstance.do_step`: the instance's time is t, then t + h."""
        inst = self.inst
        inst.time = t
        self._t.value = t
        st = self._do_step(self.handle, self._t, self._h, 1)
        if st > 1:
            raise inst.failure("fmi2DoStep", st)
        inst.time = t + h

    def fetch(self) -> None:
        if self.n_out.value:
            st = self._get_real(self.handle, self.out_vr, self.n_out, self.out_buf)
            if st > 1:
                raise self.inst.failure("fmi2GetReal", st)


def wired(inst: Any, in_vrs: list[int], out_vrs: list[int], h: float) -> Wired:
    """The component's wiring: the fast one for an FMI 2.0 instance, else the generic one."""
    return (FastWired if isinstance(inst, FmuInstance) else Wired)(inst, in_vrs, out_vrs, h)


class DiscreteFetch:
    """A recorded row's Integer (Enumeration) or Boolean outputs of one component: one
    fmi2GetInteger / fmi2GetBoolean into their slice ``buf`` of the row's c_int buffer."""

    def __init__(self, inst: Any, kind: str, vrs: list[int], buf: ctypes.Array) -> None:
        self.inst, self.kind, self.buf = inst, kind, buf
        self.vr, _ = inst.arrays(vrs, ctypes.c_int)
        self.call = "fmi2GetBoolean" if kind == "Boolean" else "fmi2GetInteger"
        if isinstance(inst, FmuInstance):
            self._fn, self._handle, self._n = inst.raw[self.call], inst.handle, c_size_t(len(vrs))

    def __call__(self) -> None:
        inst = self.inst
        if not isinstance(inst, FmuInstance):
            inst.get_int(self.kind, self.vr, self.buf)
            return
        st = self._fn(self._handle, self.vr, self._n, self.buf)
        if st > 1:
            raise inst.failure(self.call, st)


def _generic(order: list[Wired], jacobi: bool) -> Callable[[float, float], None]:
    """One step of every component through :class:`Wired`'s methods."""
    each = [(w.pull, w.step, w.fetch) for w in order]

    def gauss_seidel(t: float, h: float) -> None:
        for pull, step, fetch in each:
            pull(t)
            step(t, h)
            fetch()

    def jacobi_step(t: float, h: float) -> None:
        for pull, _, _ in each:
            pull(t)
        for _, step, _ in each:
            step(t, h)
        for _, _, fetch in each:
            fetch()

    return jacobi_step if jacobi else gauss_seidel


def _inlined(order: list[Wired], jacobi: bool) -> Callable[[float, float], None] | None:
    """One step of every component with the raw calls inlined (~1.4 µs a step less than
    :func:`_generic`), when every one is a :class:`FastWired` without input functions or
    non-Real inputs; else None. Each call and check as in :class:`FastWired`."""
    if not all(type(w) is FastWired and not w.functions and not w.slow_inputs for w in order):
        return None
    hot = [w.hot() for w in order]

    def gauss_seidel(t: float, h: float) -> None:
        for inst, sources, buf, set_real, c, in_vr, n_in, do_step, targ, harg, get_real, out_vr, n_out, out in hot:
            for i, src, j in sources:
                buf[i] = src[j]
            if n_in is not None and (st := set_real(c, in_vr, n_in, buf)) > 1:
                raise inst.failure("fmi2SetReal", st)
            inst.time = t
            targ.value = t
            if (st := do_step(c, targ, harg, 1)) > 1:
                raise inst.failure("fmi2DoStep", st)
            inst.time = t + h
            if n_out is not None and (st := get_real(c, out_vr, n_out, out)) > 1:
                raise inst.failure("fmi2GetReal", st)

    def jacobi_step(t: float, h: float) -> None:
        for inst, sources, buf, set_real, c, in_vr, n_in, _, _, _, _, _, _, _ in hot:
            for i, src, j in sources:
                buf[i] = src[j]
            if n_in is not None and (st := set_real(c, in_vr, n_in, buf)) > 1:
                raise inst.failure("fmi2SetReal", st)
        for inst, _, _, _, c, _, _, do_step, targ, harg, _, _, _, _ in hot:
            inst.time = t
            targ.value = t
            if (st := do_step(c, targ, harg, 1)) > 1:
                raise inst.failure("fmi2DoStep", st)
            inst.time = t + h
        for inst, _, _, _, c, _, _, _, _, _, get_real, out_vr, n_out, out in hot:
            if n_out is not None and (st := get_real(c, out_vr, n_out, out)) > 1:
                raise inst.failure("fmi2GetReal", st)

    return jacobi_step if jacobi else gauss_seidel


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
    advance = _inlined(order, jacobi) or _generic(order, jacobi)
    wall_start = time.perf_counter()
    pace_ns = int(round(h * 1e9))
    start_ns = time.perf_counter_ns()
    k = 0
    try:
        for k in range(n_steps):
            t = t0 + k * h
            advance(t, h)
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
