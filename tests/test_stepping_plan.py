"""The stepping plan's bounds and the C loop's FMI 3.0 element gathers (docs/interfaces.md §1).

- Every count the loops take is checked before it is narrowed to C, by one rule
  (:func:`harness.limits.count_problem`: an integer from 1 to 2^53): a ``record_every``
  of 2^64 (which C's long long would wrap to 0) or 2^64 + 1 (to 1) is refused with the
  same one-line message whichever loop is asked for, and the largest one taken (2^53)
  gives the same single row from both loops; ``max_steps`` beyond 2^53 is refused too.
- A start time where a step does not advance the time (1e300 s at 0.1 ms) is refused
  naming it; a start time of 1 s runs both loops to the same rows, time from 1 s on.
- FMI 3.0 calls take whole arrays: when the wired scalars are not those arrays' elements
  in order (connections given in reverse, a recorded subset out of order), the C loop
  gathers and scatters them as the Python loop does — the same rows bit for bit.
- The C library is built by ``python -m stage6dof.harness.cosim_c`` (``make fmus``); a
  library missing at first use is compiled then, with a note printed once.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from stage6dof.harness import cosim_c
from stage6dof.harness.errors import HarnessError, SystemDescriptionError
from stage6dof.harness.limits import MAX_COUNT
from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.harness.system import Connection, check_system

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc: the master keeps the Python loop")


@pytest.fixture(scope="module")
def short(fmu_dir, native_fmu_dir):
    return build_system(RunSpec("e1", "pid", duration_s=0.01, seed=2, fmu_kind="native"), fmu_dir=fmu_dir)


def _both(system, **kwargs):
    py = Master(system, loop="python", **kwargs).run()
    c = Master(system, loop="c", **kwargs).run()
    assert (py.status, c.status) == ("ok", "ok"), (py.error, c.error)
    assert (py.loop, c.loop, py.columns) == ("python", "c", c.columns)
    return py.rows(), c.rows()


@pytest.mark.parametrize("every", [2**64, 2**64 + 1, MAX_COUNT + 1, 0, -1, True, 1.5, "3"])
def test_a_record_every_outside_the_rule_is_refused_the_same_for_both_loops(short, every):
    messages = []
    for loop in ("python", "c"):
        with pytest.raises(HarnessError) as exc:
            Master(short, record_every=every, loop=loop)
        messages.append(str(exc.value))
    assert messages[0] == messages[1] and "\n" not in messages[0]
    assert messages[0].startswith(f"record_every = {every!r} ")


def test_the_largest_record_every_gives_the_same_single_row(short):
    py, c = _both(short, record_every=MAX_COUNT)
    assert py.shape[0] == 1 and np.array_equal(py, c)  # the row at t0 only: no step reaches 2^53


def test_a_max_steps_beyond_the_rule_is_refused_naming_it(short):
    with pytest.raises(SystemDescriptionError, match=r"max_steps = 18446744073709551616 is above the largest count"):
        Master(short, max_steps=2**64)


def test_a_start_time_where_a_step_does_not_advance_is_refused(short):
    with pytest.raises(SystemDescriptionError) as exc:
        Master(replace(short, start_s=1e300))
    assert str(exc.value) == "start = 1e+300 s: a step of 0.0001 s does not advance the time there (t + h == t)"
    with pytest.raises(SystemDescriptionError, match=r"start = inf s must be a finite time"):
        Master(replace(short, start_s=float("inf")))


def test_a_start_time_runs_both_loops_to_the_same_rows(short):
    py, c = _both(replace(short, start_s=1.0), record_every=3)
    assert np.array_equal(py, c, equal_nan=True)
    np.testing.assert_array_equal(py[:, 0], 1.0 + np.arange(py.shape[0]) * 3 * 1e-4)


def _reversed_connections(system):
    chk = check_system(system)
    wires = [Connection(f"{sc}.{s.name}", f"{tc}.{t.name}") for sc, s, tc, t in reversed(chk.connections)]
    return replace(system, connections=tuple(wires), connect_by_name=False)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_fmi3_elements_out_of_order_are_gathered_and_scattered_alike(fmu_dir, fmi3_fmu_dir, coupling):
    spec = RunSpec("e5", "dmpc", preview=10, duration_s=0.05, coupling=coupling, seed=5, fmu_kind="fmi3")
    system = _reversed_connections(build_system(spec, fmu_dir=fmu_dir))
    record = ["plant.theta_y_meas", "plant.x_meas", "controller.bound_active", "controller.V_4", "controller.V_1"]
    record += ["controller.qp_iterations", "trajectory.y_ref"]
    py, c = _both(system, record=record)
    assert py.shape == (501, 1 + len(record)) and np.array_equal(py, c)
    assert np.ptp(py[:, 2]) > 0 and np.ptp(py[:, 5]) > 0  # the scattered columns move
    natural, _ = _both(build_system(spec, fmu_dir=fmu_dir), record=record)
    assert np.array_equal(natural, py)  # the wiring's order changes no value


def test_build_compiles_the_loop_and_first_use_notes_a_missing_one_once(monkeypatch, tmp_path, capsys):
    out = subprocess.run(
        [sys.executable, "-m", "stage6dof.harness.cosim_c"], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == str(cosim_c.library_path()) and cosim_c.library_path().is_file()
    target = tmp_path / "cache" / "s6d_cosim.so"
    monkeypatch.setattr(cosim_c, "_CACHE", {})
    monkeypatch.setattr(cosim_c, "library_path", lambda: target)
    assert cosim_c.unavailable() is None and cosim_c.library() is not None and target.is_file()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "C stepping loop was not built (make fmus, stage6dof build)" in err
    assert cosim_c.unavailable() is None and capsys.readouterr().err == ""


@pytest.mark.parametrize("loop", ["python", "c"])
@pytest.mark.parametrize("every", ["18446744073709551616", "18446744073709551617", "0"])
def test_the_cli_refuses_a_record_every_outside_the_rule_in_one_line(fmu_dir, native_fmu_dir, tmp_path, loop, every):
    args = ["run", "e1", "--controller", "pid", "--duration", "0.01", "--fmu-kind", "native", "--quiet"]
    args += ["--fmu-dir", str(fmu_dir), "--loop", loop, "--record-every", every, "--out", str(tmp_path / "run")]
    proc = subprocess.run([sys.executable, "-m", "stage6dof.harness", *args], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and f"--record-every {every} " in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_the_c_loop_refuses_a_plan_outside_the_rule_itself():
    """The C side holds the same bounds (a plan the master cannot build): every < 1, k beyond
    2^53, a step that does not advance the time — refused before any step."""
    from ctypes import byref

    run = cosim_c.library()

    def call(every: int, k_end: int, t0: float = 0.0) -> tuple[int, int]:
        plan, result = cosim_c._Plan(), cosim_c._Result()
        plan.every, plan.t0, plan.h = every, t0, 1e-4
        status = run(byref(plan), 0, k_end, 0, 0, byref(result))
        return status, result.steps_done

    assert call(1, 10) == (0, 10)  # an empty system steps
    assert call(MAX_COUNT, 10) == (0, 10)
    for bad in (call(0, 10), call(-(2**63), 10), call(1, MAX_COUNT + 1), call(1, 10, 1e300)):
        assert bad == (cosim_c.BAD_PLAN, 0)
