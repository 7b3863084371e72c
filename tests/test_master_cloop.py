"""The master's C loop (harness/c/s6d_cosim.c) against its Python loop, bit for bit (docs/interfaces.md §1).

Each case runs one system twice through :class:`Master`, ``loop="python"`` and
``loop="c"``, and asserts: the same columns, every recorded column equal with
``np.array_equal`` (Reals, the DMPC's Integer ``solver_status``/``qp_iterations`` and
Boolean ``bound_active``, the time), and the same RunResult status, step count, failed
component, failed call, error text and FMU log (the Python FMUs name the folder they
were extracted to, a fresh temp folder every run: that name is masked, nothing else).

Cases: the native, the Python and the FMI 3.0 FMUs, and mixed systems (FMI 3.0 plant and
trajectory with the native FMI 2.0 or the Python DMPC); E5 with the DMPC (L = 10) and E1 with the PID
and with the DMPC under tight Δu bounds (OSQP on hundreds of steps: solver_status and
bound_active take several values); Gauss-Seidel and Jacobi; record_every 1, 3, 5 and 7;
runs of more than one recorder block (4096 rows) whose length is no multiple of the
block nor of the C loop's call size; a run that fails mid-run (the Trajectory's
frequency_scale = 1.7e308 makes its reference NaN at t = 0.1674 s: the DMPC refuses it
in fmi2SetReal) with rows, and without; a pass-through FMU whose fmi2DoStep fails at
step 30. The sinks get the same blocks: the CSV file is the same bytes, the streaming
scorer the same scores. ``loop="auto"`` runs the C loop in an ordinary run
(``RunResult.loop``), and the Python loop where a per-step Python callable is needed,
or no gcc is found (``unavailable()`` says so); FMI 3.0 and mixed systems run in C;
``loop="c"`` then refuses naming the obstacle. ``stage6dof run --loop`` writes the loop
that ran to metrics.json, the same timeseries.csv bytes either way, and a one-line
error for a C loop that cannot run or a bad value.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.cosim_c import CHUNK_STEPS, unavailable
from stage6dof.harness.errors import HarnessError
from stage6dof.harness.master import InstancePool, Master, RunResult
from stage6dof.harness.recorder import BLOCK_ROWS
from stage6dof.harness.scenarios import RunSpec, build_system, reference_for
from stage6dof.harness.scoring import BlockScorer
from stage6dof.harness.system import Component, Connection, SystemDescription
from stage6dof.plant_model.parameters import load_parameters
from tests.test_cli_errors import passthrough_fmu  # noqa: F401  (the fixture: its do_step fails at fail_at_step)

pytestmark = [
    pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc: the master keeps the Python loop"),
    # the Python Trajectory's numpy warns on the way to its NaN reference
    pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning"),
    pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning"),
]

TIGHT = {"du_max_in": 0.2, "du_max_out": 0.1}  # V per sample: OSQP on hundreds of steps (test_native_loop)
NAN_REFERENCE = {"frequency_scale": 1.7e308}  # 2π f·t overflows at t = 0.1674 s: the reference turns NaN
FAIL_STEP = 1674
DISCRETE = ("controller.solver_status", "controller.qp_iterations", "controller.bound_active")
_TMP = re.compile(r"/tmp/tmp\w+/")


@dataclass(frozen=True)
class Case:
    kind: str
    scenario: str
    controller: str
    coupling: str
    every: int
    duration_s: float
    controller_params: dict = field(default_factory=dict)
    trajectory_params: dict = field(default_factory=dict)

    @property
    def id(self) -> str:
        extra = "-tight" if self.controller_params else "-nan" if self.trajectory_params else ""
        return f"{self.kind}-{self.scenario}-{self.controller}{extra}-{self.coupling}-every{self.every}"


CASES = [
    Case("native", "e5", "dmpc", "gauss-seidel", 1, 0.55),  # 5 501 rows: one full block and a part
    Case("native", "e5", "dmpc", "jacobi", 3, 1.3),  # 4 334 rows over 4 calls of 4 096 steps
    Case("native", "e1", "pid", "gauss-seidel", 7, 0.3),
    Case("native", "e1", "dmpc", "jacobi", 1, 0.3, TIGHT),
    Case("python", "e5", "dmpc", "gauss-seidel", 1, 0.45),  # 4 501 rows: one full block and a part
    Case("python", "e1", "pid", "jacobi", 5, 0.2),
    Case("python", "e1", "dmpc", "gauss-seidel", 1, 0.2, TIGHT),
    Case("native", "e5", "dmpc", "gauss-seidel", 1, 0.2, {}, NAN_REFERENCE),
    Case("native", "e5", "dmpc", "jacobi", 5, 0.2, {}, NAN_REFERENCE),
    Case("python", "e5", "dmpc", "gauss-seidel", 1, 0.2, {}, NAN_REFERENCE),
    Case("python", "e5", "dmpc", "jacobi", 5, 0.2, {}, NAN_REFERENCE),
    Case("fmi3", "e5", "dmpc", "gauss-seidel", 1, 0.45),  # 4 501 rows: one full block and a part
    Case("fmi3", "e1", "dmpc", "jacobi", 3, 0.3, TIGHT),
    Case("fmi3", "e1", "pid", "gauss-seidel", 7, 0.3),
    Case("mixed", "e5", "dmpc", "jacobi", 1, 0.45),
    Case("mixed-python", "e1", "dmpc", "gauss-seidel", 3, 0.1, TIGHT),
    Case("fmi3", "e5", "dmpc", "gauss-seidel", 1, 0.2, {}, NAN_REFERENCE),
    Case("mixed", "e5", "dmpc", "jacobi", 5, 0.2, {}, NAN_REFERENCE),
]
FMI3_SIDE = ("plant", "trajectory")  # the FMI 3.0 components of a mixed case


def test_the_c_loop_builds_here():
    """With gcc the loop compiles (-Wall -Wextra -Werror) and its structs match their ctypes twins."""
    assert unavailable() is None


def system_of(case: Case, fmu_dir: Path) -> SystemDescription:
    preview = 10 if case.controller == "dmpc" else 0
    kind = {"mixed": "native", "mixed-python": "python"}.get(case.kind, case.kind)
    spec = RunSpec(
        case.scenario, case.controller, preview=preview, duration_s=case.duration_s, coupling=case.coupling, seed=3,
        fmu_kind=kind,
    )  # fmt: skip
    system = build_system(spec, load_parameters(), fmu_dir)
    if case.kind.startswith("mixed"):  # the FMI 3.0 plant and trajectory beside the FMI 2.0 controller
        fmi3 = build_system(replace(spec, fmu_kind="fmi3"), load_parameters(), fmu_dir)
        comps = tuple(fmi3.component(c.name) if c.name in FMI3_SIDE else c for c in system.components)
        system = replace(system, components=comps)
    if case.controller_params:
        system = system.with_parameters("controller", **case.controller_params)
    if case.trajectory_params:
        system = system.with_parameters("trajectory", **case.trajectory_params)
    return system


def outcome(r: RunResult) -> tuple:
    """Everything a run reports, the Python FMUs' extraction folders masked."""
    return (
        r.status, r.steps, r.sim_time_s, r.failed_component, r.failed_call, _TMP.sub("/TMP/", r.error or ""),
        [_TMP.sub("/TMP/", m) for m in r.log], r.columns,
    )  # fmt: skip


def assert_same_rows(py: RunResult, c: RunResult) -> np.ndarray:
    assert c.columns == py.columns
    a, b = py.rows(), c.rows()
    assert a.shape == b.shape
    for j, name in enumerate(py.columns):
        assert np.array_equal(a[:, j], b[:, j], equal_nan=True), name
    return a


@pytest.fixture(scope="module")
def pair(request, fmu_dir, native_fmu_dirs) -> tuple[Case, RunResult, RunResult]:
    case = request.param
    system = system_of(case, fmu_dir)
    py = Master(system, record_every=case.every, loop="python").run()
    c = Master(system, record_every=case.every, loop="c").run()
    return case, py, c


@pytest.mark.parametrize("pair", CASES, ids=lambda c: c.id, indirect=True)
def test_the_c_loop_equals_the_python_loop_bit_for_bit(pair):
    case, py, c = pair
    assert (py.loop, c.loop) == ("python", "c")
    assert outcome(c) == outcome(py)
    rows = assert_same_rows(py, c)
    n = round(case.duration_s / 1e-4)
    if case.trajectory_params:  # the failing runs: every row up to the failure, none after it
        call = "fmi3SetFloat64" if case.kind == "fmi3" else "fmi2SetReal"
        assert c.status == "error" and (c.failed_component, c.failed_call) == ("controller", call)
        assert c.steps == FAIL_STEP and "x_ref = nan is not a finite number" in c.error
        assert rows.shape[0] == FAIL_STEP // case.every + 1
    else:
        assert c.status == "ok" and c.steps == n
        assert rows.shape[0] == n // case.every + 1
    np.testing.assert_array_equal(rows[:, 0], np.arange(rows.shape[0]) * case.every * 1e-4)
    if case.controller_params:  # the discrete columns really vary
        col = {name: rows[:, py.columns.index(name)] for name in DISCRETE}
        status = set(col["controller.solver_status"].astype(int))  # 1 solved, 2 budget spent (docs/worst-case.md §2)
        assert 0 in status and status & {1, 2}
        assert set(col["controller.bound_active"]) == {0.0, 1.0}
        assert col["controller.qp_iterations"].max() > 0


def test_the_cases_cross_block_and_call_boundaries():
    """The long cases above span a recorder block and several C calls, at lengths no multiple of either."""
    long = [c for c in CASES if round(c.duration_s / 1e-4) // c.every + 1 > BLOCK_ROWS]
    assert {c.kind for c in long} == {"native", "python", "fmi3", "mixed"}
    assert any(round(c.duration_s / 1e-4) > 3 * CHUNK_STEPS and c.every > 1 for c in long)
    assert all((round(c.duration_s / 1e-4) // c.every + 1) % BLOCK_ROWS for c in long)


def test_a_failing_run_recording_nothing(fmu_dir, native_fmu_dir):
    system = system_of(Case("native", "e5", "dmpc", "gauss-seidel", 1, 0.2, {}, NAN_REFERENCE), fmu_dir)
    py, c = (Master(system, record=[], keep_rows=False, loop=loop).run() for loop in ("python", "c"))
    assert c.loop == "c" and outcome(c) == outcome(py)
    assert c.steps == FAIL_STEP and c.failed_call == "fmi2SetReal"


def test_a_failing_do_step_is_named_as_in_the_python_loop(passthrough_fmu):  # noqa: F811
    """Two pass-through Python FMUs, the second's do_step raises at step 30 of 100 (h = 1 ms)."""
    comps = (
        Component("first", passthrough_fmu, {}),
        Component("second", passthrough_fmu, {"fail_at_step": 30, "gain": 2.0}),
    )
    conns = tuple(Connection(f"first.y_{i}", f"second.u_{i}") for i in range(6))
    system = SystemDescription(comps, conns, step_s=1e-3, stop_s=0.1, order=("first", "second"))
    py, c = (Master(system, loop=loop).run() for loop in ("python", "c"))
    assert c.loop == "c" and outcome(c) == outcome(py)
    assert (c.status, c.failed_component, c.failed_call, c.steps) == ("error", "second", "fmi2DoStep", 30)
    assert "at t = 0.03 s" in c.error and "fail_at_step reached at step 30" in c.error
    rows = assert_same_rows(py, c)
    assert rows.shape[0] == 31 and np.array_equal(rows[:, py.columns.index("second.step_count")], np.arange(31))


def test_the_sinks_get_the_same_blocks(fmu_dir, native_fmu_dir, tmp_path):
    """A user's run (CSV file, streaming scorer): the same bytes and the same scores."""
    spec = RunSpec("e5", "dmpc", preview=10, duration_s=0.5, seed=3, fmu_kind="native")
    p = load_parameters()
    system = build_system(spec, p, fmu_dir)
    out = {}
    for loop in ("python", "c"):
        master = Master(system, out_path=tmp_path / f"{loop}.csv", loop=loop)
        scorer = BlockScorer(reference_for(spec, p), ["time", *master.record], 0.0)
        master.sinks.append(scorer)
        result = master.run()
        assert result.status == "ok" and result.loop == loop
        out[loop] = ((tmp_path / f"{loop}.csv").read_bytes(), scorer.result())
    assert out["c"][0] == out["python"][0] and out["c"][0].count(b"\n") == 5002  # header + 5 001 rows
    assert out["c"][1] == out["python"][1]


def test_zero_start_inputs_and_pooled_instances(fmu_dir, native_fmu_dir):
    system = system_of(Case("native", "e5", "dmpc", "gauss-seidel", 1, 0.05), fmu_dir)
    py = Master(system, start_inputs="zero", loop="python").run()
    c = Master(system, start_inputs="zero", loop="c").run()
    assert_same_rows(py, c)
    pool = InstancePool()
    try:
        first = Master(system, pool=pool, loop="c").run().rows()
        again = Master(system, pool=pool, loop="c").run().rows()
    finally:
        pool.close()
    fresh = Master(system, loop="python").run().rows()
    assert np.array_equal(first, fresh) and np.array_equal(again, fresh)


def test_auto_picks_the_c_loop_unless_a_python_callable_runs_each_step(fmu_dir, native_fmu_dir, fmi3_fmu_dir):
    system = system_of(Case("native", "e1", "pid", "gauss-seidel", 1, 0.01), fmu_dir)
    assert Master(system).run().loop == "c"
    seen: list[int] = []
    hooked = Master(system, on_step=lambda k, t: seen.append(k)).run()
    assert hooked.loop == "python" and seen == list(range(100))
    p = load_parameters()
    inputs = {f"plant.V_{i}": (lambda t: p.actuator.V_bias) for i in range(1, 7)}
    open_loop = build_system(RunSpec("e2", "none", duration_s=0.01, fmu_kind="native"), p, fmu_dir)
    assert Master(open_loop, inputs=inputs).run().loop == "python"
    fmi3 = build_system(RunSpec("e5", "dmpc", duration_s=0.01, fmu_kind="fmi3"), p, fmu_dir)
    assert Master(fmi3).c_loop_obstacle is None and Master(fmi3).run().loop == "c"
    with pytest.raises(HarnessError, match=r"loop='c': an on_step hook"):
        Master(system, on_step=lambda k, t: None, loop="c")
    with pytest.raises(HarnessError, match="loop must be one of auto, python, c"):
        Master(system, loop="fast")


def test_cli_run_loop_option(fmu_dir, native_fmu_dir, tmp_path, capsys):
    """``stage6dof run --loop``: metrics.json names the loop that ran, the two runs' rows are the
    same bytes; a C loop that cannot run (real-time pacing) and a bad value are one-line errors."""
    from stage6dof.harness.cli import LOOP_CHOICES, main
    from stage6dof.harness.master import LOOPS

    assert LOOP_CHOICES == LOOPS
    base = ["run", "e1", "--controller", "pid", "--duration", "0.02", "--fmu-kind", "native", "--quiet"]
    base += ["--fmu-dir", str(fmu_dir)]
    for loop in ("c", "python"):
        assert main([*base, "--loop", loop, "--out", str(tmp_path / loop)]) == 0
        metrics = json.loads((tmp_path / loop / "metrics.json").read_text())
        assert (metrics["status"], metrics["loop"], metrics["steps"]) == ("ok", loop, 200)
    assert (tmp_path / "c" / "timeseries.csv").read_bytes() == (tmp_path / "python" / "timeseries.csv").read_bytes()
    capsys.readouterr()
    assert main([*base, "--loop", "c", "--realtime", "--out", str(tmp_path / "rt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "loop='c': real-time pacing runs in the Python loop" in err
    with pytest.raises(SystemExit) as exc:
        main([*base, "--loop", "fast", "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "--loop" in err and "'fast'" in err


def test_without_gcc_auto_falls_back_and_says_why(fmu_dir, native_fmu_dir, monkeypatch, tmp_path):
    """No compiler (and no library built yet): ``unavailable()`` names the reason, "auto" runs
    the Python loop with the same rows, ``loop="c"`` refuses naming it."""
    from types import SimpleNamespace

    from stage6dof.harness import cosim_c

    system = system_of(Case("native", "e1", "pid", "gauss-seidel", 1, 0.01), fmu_dir)
    with_c = Master(system).run()
    monkeypatch.setattr(cosim_c, "_CACHE", {})
    monkeypatch.setattr(cosim_c, "shutil", SimpleNamespace(which=lambda name: None))
    monkeypatch.setattr(cosim_c, "library_path", lambda: tmp_path / "missing" / "s6d_cosim.so")
    assert cosim_c.unavailable() == "the C loop cannot be built (gcc not found)"
    master = Master(system)
    assert master.c_loop_obstacle == cosim_c.unavailable()
    without = master.run()
    assert (with_c.loop, without.loop) == ("c", "python")
    assert np.array_equal(without.rows(), with_c.rows())
    with pytest.raises(HarnessError, match=r"loop='c': the C loop cannot be built \(gcc not found\)"):
        Master(system, loop="c")
