"""The recorder: blocks, formats, SIGKILL, scoring from the blocks (docs/interfaces.md §6).

- One co-simulation recorded at once to CSV, to the Arrow stream, to Parquet and in
  memory: the four arrays are the same bit for bit (and the CSV reads back identically
  with numpy's own parser too).
- Synthetic blocks with NaN, ±inf, −0, subnormals and extremes round-trip bit for bit.
- A run killed with SIGKILL after N blocks leaves a file that reads back with at least N
  blocks of rows, each of them whole (times exactly k·h, no torn row).
- The scorer fed the blocks gives the scores of the whole arrays.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.harness.master import Master
from stage6dof.harness.recorder import BLOCK_ROWS, Recorder
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.harness.scoring import BlockScorer, score_csv, score_rows
from stage6dof.harness.timeseries import (
    PARQUET_FALLBACK,
    ArrowStreamWriter,
    ParquetBlockWriter,
    read_timeseries,
    timeseries_path,
)
from stage6dof.plant_model.parameters import load_parameters

ROOT = Path(__file__).resolve().parent.parent


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def test_one_run_to_csv_arrow_parquet_and_memory_is_the_same_array(fmu_dir, tmp_path):
    p = load_parameters()
    system = build_system(RunSpec("e5", "dmpc", duration_s=0.45), p, fmu_dir)  # 4501 rows: two blocks
    master = Master(system, out_path=tmp_path / "timeseries.csv", keep_rows=True)
    columns = ["time", *master.record]
    arrow = ArrowStreamWriter(tmp_path / "timeseries.arrows", columns)
    parquet = ParquetBlockWriter(tmp_path / "timeseries.parquet", columns)
    master.sinks += [arrow, parquet]
    result = master.run()
    assert result.status == "ok" and result.steps == 4500
    memory = result.recorder.rows()
    assert memory.shape == (4501, len(columns)) and memory.shape[0] > BLOCK_ROWS
    assert np.ptp(memory[:, columns.index("plant.x")]) > 1e-6  # the loop moved
    ints = memory[:, [columns.index(f"controller.{n}") for n in ("solver_status", "qp_iterations", "bound_active")]]
    np.testing.assert_array_equal(ints, np.round(ints))  # Integer and Boolean outputs, as floats
    for name in ("timeseries.csv", "timeseries.arrows", "timeseries.parquet"):
        cols, back = read_timeseries(tmp_path / name)
        assert cols == columns
        np.testing.assert_array_equal(_bits(back), _bits(memory), err_msg=name)
    assert not (tmp_path / PARQUET_FALLBACK).exists()  # the fallback goes once the footer is written
    lt = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(_bits(lt), _bits(memory))
    np.testing.assert_array_equal(memory[:, 0], np.arange(4501) * system.step_s)


def test_every_double_round_trips_through_the_csv_file_exactly(tmp_path):
    """The CSV text (Arrow's writer) reads back to the same float64 bits, whatever the reader:
    every kind of double (random bit patterns), subnormals, ±0, the extremes, nan and ±inf;
    judged on the round trip, not on ``repr``'s spelling."""
    rng = np.random.default_rng(3)
    x = np.concatenate(
        [
            rng.integers(0, 2**64, size=60_000, dtype=np.uint64).view(np.float64),  # every kind of double
            rng.integers(1, 2**52, size=4_000, dtype=np.uint64).view(np.float64),  # subnormals
            rng.normal(size=20_000) * 10.0 ** rng.integers(-20, 20, 20_000),
            np.arange(-500, 500) * 0.5,
            [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, -5e-324, 2.2250738585072014e-308, 2.225073858507201e-308],
            [1.7976931348623157e308, -1.7976931348623157e308, 1e16, 9999999999999998.0, 1e-4, 1e-5, 2.0**53, 1 / 3],
        ]
    )
    x = x[: x.size - x.size % 6].reshape(-1, 6)
    path = tmp_path / "timeseries.csv"
    rec = Recorder(["a", "b", "c", "d", "e"], path=path, block_rows=5000)
    for row in x:
        rec.append(list(row))
    rec.close()
    nan = np.isnan(x)
    assert 0 < nan.sum() < 200  # NaNs with payloads among the random patterns: read back as NaN
    _, back = read_timeseries(path)
    lines = path.read_text().splitlines()[1:]
    parsed = np.array([[float(v) for v in line.split(",")] for line in lines])  # Python's own parser
    for read in (back, parsed, np.loadtxt(path, delimiter=",", skiprows=1)):
        np.testing.assert_array_equal(np.isnan(read), nan)
        np.testing.assert_array_equal(_bits(read)[~nan], _bits(x)[~nan])
    assert len(path.read_bytes()) < 26 * x.size  # shortest digits, not fixed-width padding


@pytest.mark.parametrize("fmt", ["csv", "arrow", "parquet"])
def test_special_values_round_trip_bit_for_bit_across_blocks(tmp_path, fmt):
    rng = np.random.default_rng(7)
    rows = rng.normal(size=(23, 5)) * 10.0 ** rng.integers(-12, 12, size=(23, 5))
    rows[0] = [0.0, -0.0, np.nan, np.inf, -np.inf]
    rows[1] = [5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1e16]
    rows[2] = [1 / 3, 2.0**-1074 * 3, 123456789012.0, -1e-300, 50.0]
    rows[:, 0] = np.arange(23) * 1e-4
    path = timeseries_path(tmp_path, fmt)
    rec = Recorder(["a", "b", "c", "d"], path=path, keep=True, block_rows=5)  # 4 full blocks + 3 rows
    for r in rows:
        rec.append(list(r))
    rec.close()
    cols, back = read_timeseries(path)
    assert cols == ["time", "a", "b", "c", "d"]
    np.testing.assert_array_equal(_bits(back), _bits(rows))
    np.testing.assert_array_equal(_bits(rec.rows()), _bits(rows))


def _kill_after_blocks(fmu_dir: Path, out: Path, fmt: str, blocks: int, timeout_s: float = 240.0) -> int:
    """Start a 60 s run, SIGKILL it once its file holds ``blocks`` blocks; returns the rows seen then."""
    path = timeseries_path(out, fmt)
    cmd = [sys.executable, "-m", "stage6dof.harness", "run", "e5", "--duration", "60", "--quiet"]
    cmd += ["--format", fmt, "--out", str(out), "--fmu-dir", str(fmu_dir)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen = 0
    try:
        deadline = time.monotonic() + timeout_s
        while seen < blocks * BLOCK_ROWS:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, f"no {blocks} blocks after {timeout_s} s"
            time.sleep(0.2)
            if path.exists() or (out / PARQUET_FALLBACK).exists():
                seen = read_timeseries(path)[1].shape[0]
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return seen


@pytest.mark.parametrize("fmt", ["csv", "arrow", "parquet"])
def test_sigkill_leaves_a_file_readable_up_to_its_last_full_block(fmu_dir, tmp_path, fmt):
    blocks = 3
    seen = _kill_after_blocks(fmu_dir, tmp_path, fmt, blocks)
    cols, rows = read_timeseries(timeseries_path(tmp_path, fmt))
    assert rows.shape[0] >= seen >= blocks * BLOCK_ROWS
    assert rows.shape[0] % BLOCK_ROWS == 0 or fmt == "csv"  # whole blocks (CSV: whole lines)
    np.testing.assert_array_equal(rows[:, 0], np.arange(rows.shape[0]) * 1e-4)  # no torn row
    # time, 33 FMU outputs, and r(t) beside the Trajectory's led output (docs/running.md §2)
    assert np.isfinite(rows).all() and len(cols) == rows.shape[1] == 34 + 6
    assert "trajectory.x_ref" in cols and "trajectory.x_ref_led" in cols
    if fmt == "parquet":
        assert (tmp_path / PARQUET_FALLBACK).exists()  # no footer: read from the fallback stream
    assert not (tmp_path / "metrics.json").exists()  # it really died mid-run


def test_scorer_fed_blocks_gives_the_scores_of_the_whole_arrays(fmu_dir, tmp_path):
    p = load_parameters()
    ref = scenario_reference("e5", p)
    system = build_system(RunSpec("e5", "dmpc", duration_s=1.2), p, fmu_dir)
    master = Master(system, out_path=tmp_path / "timeseries.arrows", keep_rows=True)
    columns = ["time", *master.record]
    scorer = BlockScorer(ref, columns, None)
    master.sinks.append(scorer)
    result = master.run()
    assert result.status == "ok"
    streamed, whole = scorer.result(), score_rows(ref, columns, result.recorder.rows(), None)
    assert streamed["window_start_s"] == whole["window_start_s"] == 1.0
    for axis, e in whole["axes"].items():
        for key, v in e.items():
            if v is None:
                assert streamed["axes"][axis][key] is None
            elif key.startswith("rms"):
                assert streamed["axes"][axis][key] == pytest.approx(v, rel=1e-12)  # sums per block
            else:
                assert streamed["axes"][axis][key] == v, (axis, key)
    assert whole["axes"]["x"]["max_error"] > 0
    assert score_csv(ref, tmp_path / "timeseries.arrows", None) == streamed  # the file, block by block


def test_a_run_recording_nothing_keeps_no_rows(fmu_dir):
    system = build_system(RunSpec("e5", "dmpc", duration_s=0.01), load_parameters(), fmu_dir)
    result = Master(system, record=[], keep_rows=False).run()
    assert result.status == "ok" and result.steps == 100
    assert not result.recorder.active and result.recorder.rows_recorded == 0


def test_local_pool_workers_and_this_process_use_one_blas_thread():
    from stage6dof.harness.blas import loaded_blas_threads
    from stage6dof.harness.sweep.engines import LocalEngine

    here = loaded_blas_threads()
    assert here and set(here.values()) == {1}  # numpy was loaded before the harness: pinned after
    pool = LocalEngine(2)._new_pool()
    try:
        reports = [pool.submit(_worker_blas).result(timeout=120) for _ in range(2)]
    finally:
        pool.shutdown()
    for env, threads in reports:
        assert env == "1" and threads and set(threads.values()) == {1}


def _worker_blas() -> tuple[str | None, dict[str, int]]:
    import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS too)

    from stage6dof.harness.blas import loaded_blas_threads

    return os.environ.get("OPENBLAS_NUM_THREADS"), loaded_blas_threads()


def test_integer_and_boolean_outputs_land_in_their_own_columns(fmu_dir):
    """Tight Δu bounds make the DMPC call OSQP: its Integer and Boolean outputs move."""
    system = build_system(RunSpec("e5", "dmpc", preview=0, duration_s=0.02), load_parameters(), fmu_dir)
    system = system.with_parameters("controller", du_max_in=0.05, du_max_out=0.05)
    every = Master(system).run()
    names = ("controller.solver_status", "controller.qp_iterations", "controller.bound_active")
    rows = every.rows()
    for name in names:
        alone = Master(system, record=[name, "plant.x"]).run().rows()  # the same run, this column alone
        np.testing.assert_array_equal(rows[:, every.columns.index(name)], alone[:, 1], err_msg=name)
        np.testing.assert_array_equal(rows[:, every.columns.index("plant.x")], alone[:, 2])
    assert set(np.unique(rows[:, every.columns.index("controller.bound_active")])) == {0.0, 1.0}
    assert rows[:, every.columns.index("controller.qp_iterations")].max() > 1
