"""The master algorithm: fixed-step co-simulation of FMI 2.0 and FMI 3.0 FMUs (docs/interfaces.md §1).

- Gauss-Seidel (default): the FMUs step one after another in the system's ``order``
  (ours: controller, plant, trajectory), each reading the newest outputs; Jacobi: all
  read the outputs of t_k, then all step.
- Before the first step the connected outputs' values are copied into the inputs (as
  libcosim does), so the plant sees the controller's 50 V bias from t_0
  (``start_inputs="zero"`` starts them at 0 instead, as fmpy's SSP simulator does).
- Times are t_k = t_0 + k·h from the integer k (no drift); t_0 is the description's
  ``start_s`` (0 s unless given), refused where a step does not advance the time
  (t + h == t, e.g. at 1e300 s).
- Every count the loops take (the step count, ``record_every``, ``max_steps``) is an
  integer from 1 to 2^53, checked before it reaches C (:func:`harness.limits.count_problem`):
  both loops run the same rows or the run is refused with the same one-line message.
- A run of more than ``max_steps`` steps (the description's, or ``Master(max_steps=…)``;
  default 10^8, :mod:`harness.limits`) is refused before any FMU is loaded.
- Every FMI status is checked. On error/discard/fatal the run stops, the rows up to
  that time stay on disk, and the result names the FMU, the call, the time and the
  FMU's log. The FMUs' folders are removed, also on error.
- Rows are recorded at t_0 and after every ``record_every``-th step: row k holds the
  outputs at t_k (so a controller's V at t_{k+1} is the u(k) it applied over [t_k, t_k+1)).
  A row is a copy of the output buffers into the recorder's preallocated block
  (:mod:`harness.recorder`); full blocks go to the file writer and the other sinks in
  the recorder's writer thread.
- Two stepping loops make the same calls on the same buffers, bit for bit:
  ``loop="python"`` (:mod:`harness.stepping`, the readable reference) and ``loop="c"``
  (:mod:`harness.cosim_c`, the GIL released while it steps), each on any mix of FMI 2.0
  and FMI 3.0 components through the instances' shared protocol (:mod:`harness.fmu_base`).
  ``"auto"`` (default) takes the C loop unless the run needs Python each step
  (``on_step``, real-time pacing, input functions), has a non-Real connection, or the C
  loop cannot be built (:attr:`Master.c_loop_obstacle` says which); ``RunResult.loop``
  says which ran.
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..plant_model.conventions import JACOBI
from .errors import FmuCallError, HarnessError, SystemDescriptionError
from .fmu_base import InstanceBase
from .instances import open_instance
from .limits import count_problem, max_steps_value, step_limit_problem
from .recorder import Recorder, Source
from .stepping import DiscreteFetch, Wired, python_loop
from .system import CheckedSystem, SystemDescription, check_system

__all__ = ["RunResult", "RunOptions", "Master", "InstancePool", "run_system", "LOOPS"]

LOOPS = ("auto", "python", "c")  # Master(loop=…): the C loop where it can run, or either one


class InstancePool:
    """FMU instances kept between runs and reused through fmi2Reset (sweeps: one pool per worker).

    A run takes an instance per (component name, FMU file) if one is free, else makes one;
    after a run that ended well the instance is reset and returned; after a failure it is
    freed instead (its state is not to be trusted). :meth:`close` frees them all.
    """

    def __init__(self) -> None:
        self._free: dict[tuple[str, str], list[InstanceBase]] = {}

    def take(self, name: str, fmu: Path, model: Any) -> InstanceBase:
        free = self._free.get((name, str(fmu)))
        return free.pop() if free else open_instance(name, fmu, model)

    def give_back(self, name: str, fmu: Path, inst: InstanceBase) -> None:
        try:
            inst.reset()
        except FmuCallError:
            inst.close()
            return
        self._free.setdefault((name, str(fmu)), []).append(inst)

    def close(self) -> None:
        for insts in self._free.values():
            for inst in insts:
                inst.close()
        self._free.clear()


@dataclass
class RunResult:
    """What a run did: status, error, counts, timing, where the rows are."""

    status: str  # "ok" | "error" | "interrupted"
    error: str | None
    steps: int
    sim_time_s: float
    wall_s: float
    setup_s: float
    columns: list[str]
    timeseries: Path | None
    failed_component: str | None = None
    failed_call: str | None = None
    log: list[str] = field(default_factory=list)
    recorder: Recorder | None = field(default=None, repr=False)
    guids: dict[str, str] = field(default_factory=dict)
    loop: str | None = None  # the stepping loop that ran: "python" (harness.stepping), "c" (harness.cosim_c)
    loop_cpu_s: float = 0.0  # CPU seconds of the stepping thread in the loop (the writer thread not counted)

    def rows(self) -> Any:
        """The recorded rows as an array (time first)."""
        if self.recorder is None:
            raise HarnessError("this run kept no rows")
        return self.recorder.rows()


@dataclass(frozen=True)
class RunOptions:
    """How :class:`Master` runs a system; each field is also a keyword of ``Master(system, …)``."""

    record: Sequence[str] | None = None  # component.variable to record (None: every non-String output)
    record_every: int = 1  # a row after every N-th step (harness.limits.count_problem)
    out_path: str | Path | None = None  # the time-series file, any format (None: no file)
    record_format: str | None = None  # csv | arrow | parquet (default: from the file name)
    sinks: Sequence[Any] = ()  # more block sinks (a streaming scorer …), harness.recorder
    keep_rows: bool | None = None  # rows in memory (default: when there is no file)
    progress: bool = False
    realtime: bool = False  # pace the steps to the wall clock (the Python loop)
    on_step: Callable[[int, float], bool | None] | None = None  # called after each step; False stops
    inputs: dict[str, Callable[[float], float]] | None = None  # input functions of t_k
    start_inputs: str = "copy"  # "copy": connected outputs into the inputs before step 0; "zero"
    pool: InstancePool | None = None  # instances kept between runs
    max_steps: int | None = None  # replaces the description's limit
    loop: str = "auto"  # LOOPS


class Master:
    """Runs one :class:`SystemDescription` (validated by :func:`check_system`) with
    :class:`RunOptions` (``options``, and/or its fields as keywords)."""

    def __init__(
        self, system: SystemDescription | CheckedSystem, options: RunOptions | None = None, **fields: Any
    ) -> None:
        o = replace(options or RunOptions(), **fields)
        if o.max_steps is not None:  # the caller's limit replaces the description's
            if isinstance(system, CheckedSystem):
                system = replace(system, description=replace(system.description, max_steps=o.max_steps))
            else:
                system = replace(system, max_steps=o.max_steps)
        self.checked = system if isinstance(system, CheckedSystem) else check_system(system)
        self.n_steps = _steps_of(self.checked.description)
        if problem := count_problem("record_every =", o.record_every):
            raise HarnessError(problem)
        self.record_every = o.record_every
        self.out_path = Path(o.out_path) if o.out_path is not None else None
        self.record_format = o.record_format
        self.sinks = list(o.sinks)
        self.keep_rows = (self.out_path is None) if o.keep_rows is None else bool(o.keep_rows)
        self.progress, self.realtime, self.on_step = o.progress, o.realtime, o.on_step
        self.record = list(o.record) if o.record is not None else self._default_record()
        self._check_record()
        self.inputs = dict(o.inputs or {})
        self._check_inputs()
        if o.start_inputs not in ("copy", "zero"):
            raise HarnessError(f"start_inputs must be 'copy' or 'zero', got {o.start_inputs!r}")
        self.start_inputs = o.start_inputs
        self.pool = o.pool
        if o.loop not in LOOPS:
            raise HarnessError(f"loop must be one of {', '.join(LOOPS)}, got {o.loop!r}")
        self.loop = o.loop
        self.c_loop_obstacle = None if o.loop == "python" else self._c_loop_obstacle()
        if o.loop == "c" and self.c_loop_obstacle:
            raise HarnessError(f"loop='c': {self.c_loop_obstacle}")

    # --- what is recorded ------------------------------------------------------------------
    def _default_record(self) -> list[str]:
        out = []
        for comp in (c.name for c in self.checked.description.components):
            for v in self.checked.variables[comp].values():
                if v.causality == "output" and v.type != "String":
                    out.append(f"{comp}.{v.name}")
        return out

    def _check_record(self) -> None:
        for ref in self.record:
            comp, _, var = ref.partition(".")
            if comp not in self.checked.variables or var not in self.checked.variables[comp]:
                raise HarnessError(f"cannot record {ref!r}: no such component variable")

    def _check_inputs(self) -> None:
        connected = {f"{tc}.{t.name}" for _sc, _s, tc, t in self.checked.connections}
        for ref in self.inputs:
            comp, _, var = ref.partition(".")
            v = self.checked.variables.get(comp, {}).get(var)
            if v is None or v.causality != "input" or v.type != "Real":
                raise HarnessError(f"input function for {ref!r}: not a Real input of the system")
            if ref in connected:
                raise HarnessError(f"input function for {ref!r}: that input is connected already")

    def _c_loop_obstacle(self) -> str | None:
        """Why this run needs the Python loop (None: the C loop can run it)."""
        if self.on_step is not None:
            return "an on_step hook is called from the Python loop"
        if self.realtime:
            return "real-time pacing runs in the Python loop"
        if self.inputs:
            return "input functions of t are Python callables"
        for sc, s, tc, t in self.checked.connections:
            if s.type != "Real":
                return f"{sc}.{s.name} -> {tc}.{t.name} is {s.type} (the C loop copies Reals only)"
        from .cosim_c import unavailable

        return unavailable()

    # --- the run ---------------------------------------------------------------------------
    def run(self) -> RunResult:
        desc = self.checked.description
        self.loop_used: str | None = None
        self.loop_cpu_s = 0.0
        t_setup = time.perf_counter()
        instances: dict[str, InstanceBase] = {}
        recorder: Recorder | None = None
        steps_done = 0
        wall = 0.0
        setup_s: float | None = None
        status = "error"  # until the run ends well (an unexpected exception frees, never pools)
        t0 = desc.start_s
        h = desc.step_s
        n_steps = self.n_steps
        try:
            self._instantiate(instances, t0, t0 + n_steps * h)
            wired, record_plan = self._wire(instances, h)
            for w in wired.values():
                w.fetch()
            recorder, sample, fetchers = self._recorder(wired, record_plan)
            sample(t0)
            if self.start_inputs == "zero":  # fmpy's SSP simulator: every connected input 0 at the first step
                for w in wired.values():
                    for i in range(len(w.out_buf)):
                        w.out_buf[i] = 0.0
            for w in wired.values():  # connected outputs → inputs before the first step
                w.pull(t0)
            setup_s = time.perf_counter() - t_setup
            steps_done, wall = self._loop(desc, wired, (recorder, sample, fetchers), n_steps, t0, h)
            for inst in instances.values():
                inst.terminate()
            status, error, comp, call, log = "ok", None, None, None, []
        except FmuCallError as exc:
            setup_s = setup_s if setup_s is not None else time.perf_counter() - t_setup
            steps_done = getattr(exc, "steps_done", steps_done)
            wall = getattr(exc, "wall_s", wall)
            status, error, comp, call, log = "error", str(exc), exc.component, exc.call, exc.log
        except KeyboardInterrupt as exc:
            setup_s = setup_s if setup_s is not None else time.perf_counter() - t_setup
            steps_done = getattr(exc, "steps_done", steps_done)
            wall = getattr(exc, "wall_s", wall)
            status, error, comp, call, log = "interrupted", "interrupted by the user", None, None, []
        finally:
            if recorder is not None:
                recorder.close()
            reuse = self.pool is not None and status == "ok"
            for c in desc.components:
                inst = instances.get(c.name)
                if inst is not None and reuse:
                    self.pool.give_back(c.name, c.fmu, inst)
                elif inst is not None:
                    inst.close()
        guids = {name: m.guid for name, m in self.checked.models.items()}
        return RunResult(
            status,
            error,
            steps_done,
            steps_done * h,
            wall,
            setup_s,
            recorder.columns if recorder else ["time", *self.record],
            self.out_path,
            comp,
            call,
            log,
            recorder,
            guids,
            self.loop_used,
            self.loop_cpu_s,
        )

    def _instantiate(self, instances: dict[str, InstanceBase], t0: float, t_end: float) -> None:
        """Every component into ``instances`` (from the pool or loaded), its parameters set, set up
        for [t0, t_end] and initialised; ``instances`` holds what was opened also when this fails."""
        desc = self.checked.description
        for c in desc.components:
            model = self.checked.models[c.name]
            instances[c.name] = (
                self.pool.take(c.name, c.fmu, model) if self.pool is not None else open_instance(c.name, c.fmu, model)
            )
        for c in desc.components:
            inst = instances[c.name]
            for name, value in c.parameters.items():
                inst.set_value(name, value)
            inst.setup(t0, t_end)
            inst.enter_initialization()
        for c in desc.components:
            instances[c.name].exit_initialization()

    def _wire(self, instances: dict[str, InstanceBase], h: float) -> tuple[dict[str, Wired], list]:
        chk = self.checked
        real_in: dict[str, list] = {c: [] for c in instances}
        real_out: dict[str, list[int]] = {c: [] for c in instances}
        slow: list = []
        # recorded Real outputs first, in record order: a row is then a few buffer slices
        for ref in self.record:
            comp, _, var = ref.partition(".")
            v = chk.variables[comp][var]
            if v.type == "Real" and v.causality == "output" and v.valueReference not in real_out[comp]:
                real_out[comp].append(v.valueReference)
        for sc, s, tc, t in chk.connections:
            if s.type == "Real":
                if s.valueReference not in real_out[sc]:
                    real_out[sc].append(s.valueReference)
                real_in[tc].append((t.valueReference, sc, s.valueReference))
            else:
                slow.append((sc, s, tc, t))
        record_plan = []
        for ref in self.record:
            comp, _, var = ref.partition(".")
            v = chk.variables[comp][var]
            if v.type == "Real" and v.causality == "output":
                if v.valueReference not in real_out[comp]:
                    real_out[comp].append(v.valueReference)
                record_plan.append(("real", comp, real_out[comp].index(v.valueReference)))
            else:
                record_plan.append((v.type, comp, v.valueReference))
        fn_in: dict[str, list] = {c: [] for c in instances}
        for ref, fn in self.inputs.items():
            comp, _, var = ref.partition(".")
            fn_in[comp].append((chk.variables[comp][var].valueReference, fn))
        wired = {
            c: Wired(instances[c], [vr for vr, _, _ in real_in[c]] + [vr for vr, _ in fn_in[c]], real_out[c])
            for c in instances
        }
        for c, items in real_in.items():
            for i, (_vr, sc, svr) in enumerate(items):
                wired[c].sources.append((i, wired[sc].out_buf, real_out[sc].index(svr)))
            for i, (_vr, fn) in enumerate(fn_in[c], start=len(items)):
                wired[c].functions.append((i, fn))
        for sc, s, tc, t in slow:
            wired[tc].slow_inputs.append((t.type, t.valueReference, wired[sc], s.type, s.valueReference))
        return wired, record_plan

    def _recorder(self, wired: dict[str, Wired], plan: list) -> tuple[Recorder, Callable[[float], None], list]:
        """The run's recorder, its row capture ``sample(t)`` (time first, then ``self.record``)
        and the discrete fetches ``sample`` makes first.

        Reals are copied straight from the components' output buffers; Integers and
        Booleans are fetched into one buffer per FMU and kind (one call each) first.
        """
        discrete: dict[tuple[str, str], list[int]] = {}
        for kind, comp, vr in plan:
            if kind != "real":
                discrete.setdefault((comp, "Boolean" if kind == "Boolean" else "Integer"), []).append(vr)
        fetchers = []
        ints = (ctypes.c_int * sum(len(v) for v in discrete.values()))()  # one buffer: one copy per row
        starts: dict[tuple[str, str], int] = {}
        offset = 0
        for (comp, kind), vrs in discrete.items():
            starts[(comp, kind)] = offset
            buf = (ctypes.c_int * len(vrs)).from_buffer(ints, offset * ctypes.sizeof(ctypes.c_int))
            fetchers.append(DiscreteFetch(wired[comp].inst, kind, vrs, buf))
            offset += len(vrs)
        placed: dict[int, tuple[ctypes.Array, list[tuple[int, int]]]] = {}
        for col, (kind, comp, idx) in enumerate(plan, start=1):
            if kind == "real":
                buf, i = wired[comp].out_buf, idx
            else:
                key = (comp, "Boolean" if kind == "Boolean" else "Integer")
                buf, i = ints, starts[key] + discrete[key].index(idx)
            placed.setdefault(id(buf), (buf, []))[1].append((i, col))
        recorder = Recorder(
            self.record,
            path=self.out_path,
            fmt=self.record_format,
            sinks=self.sinks,
            keep=self.keep_rows,
            sources=[Source(buf, cols) for buf, cols in placed.values()],
        )
        capture = recorder.capture
        if not recorder.active:
            return recorder, _no_row, fetchers
        if not fetchers:
            return recorder, capture, fetchers

        def sample(t: float) -> None:
            for fetch in fetchers:
                fetch()
            capture(t)

        return recorder, sample, fetchers

    def _loop(
        self,
        desc: SystemDescription,
        wired: dict[str, Wired],
        recording: tuple[Recorder, Callable[[float], None], list[DiscreteFetch]],
        n_steps: int,
        t0: float,
        h: float,
    ) -> tuple[int, float]:
        """The C loop where it can run (``loop`` "auto" or "c"), else the Python loop; the same numbers."""
        recorder, sample, fetchers = recording
        order = [wired[name] for name in self.checked.order]
        jacobi = desc.coupling == JACOBI
        use_c = self.loop != "python" and self.c_loop_obstacle is None
        self.loop_used = "c" if use_c else "python"
        bar = _progress(n_steps) if self.progress else None
        cpu = time.thread_time()
        try:
            if use_c:
                from .cosim_c import CLoop

                active = recorder if recorder.active else None
                return CLoop(order, jacobi, fetchers, active, (t0, h, self.record_every)).run(n_steps, bar)
            return python_loop(
                order, jacobi, sample, (n_steps, t0, h, self.record_every), bar, self.on_step, self.realtime
            )
        finally:
            self.loop_cpu_s = time.thread_time() - cpu
            if bar is not None:
                bar.close()


def _steps_of(desc: SystemDescription) -> int:
    """The run's step count, refused above ``desc.max_steps`` or where a step from the start
    time does not advance the time (also for a pre-checked system)."""
    problem = max_steps_value(desc.max_steps) or step_limit_problem(desc.stop_s, desc.step_s, desc.max_steps)
    n = 0 if problem else int(round(desc.stop_s / desc.step_s))
    problem = problem or _time_problem(desc.start_s, desc.step_s, n)
    if problem:
        raise SystemDescriptionError((f"{desc.origin}: " if desc.origin else "") + problem)
    return n


def _time_problem(t0: float, h: float, n: int) -> str | None:
    """Why t_k = t0 + k·h is not a strictly increasing, finite sequence for k = 0 … n, or None."""
    if not math.isfinite(t0):
        return f"start = {t0!r} s must be a finite time"
    if not (t0 + h > t0 and t0 + n * h > t0 + (n - 1) * h and math.isfinite(t0 + n * h)):
        return f"start = {t0!r} s: a step of {h!r} s does not advance the time there (t + h == t)"
    return None


def _no_row(t: float) -> None:
    """The capture of a run that records nothing."""


def _progress(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, leave=False, mininterval=0.5)


def run_system(system: SystemDescription, **kwargs: Any) -> RunResult:
    """Check and run ``system`` (see :class:`Master` for the options)."""
    return Master(system, **kwargs).run()
