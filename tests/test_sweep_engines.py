"""examples/sweep-small.toml on every engine: the same table bit for bit (slow).

The local pool with 1 and with 2 workers and a 2-worker Dask LocalCluster run the same
8 runs; every column but the timings and the worker ids is identical, floats compared
by their bits. This holds because every process that runs a co-simulation pins
BLAS/OpenMP to one thread (harness.blas): with the machine's default thread count in
the local workers, the error columns differed in the last bits from Dask's.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from stage6dof.harness.sweep.driver import run_sweep
from stage6dof.harness.sweep.results import TIMING_COLUMNS, read_parquet
from stage6dof.harness.sweep.spec import load_sweep

ROOT = Path(__file__).resolve().parent.parent


def _exact(rows: list[dict]) -> list[dict]:
    """Rows without the timing columns, floats as their bit patterns (NaN-safe, −0 ≠ 0)."""
    out = []
    for r in rows:
        out.append(
            {k: struct.pack("<d", v) if isinstance(v, float) else v for k, v in r.items() if k not in TIMING_COLUMNS}
        )
    return out


@pytest.mark.slow
def test_sweep_small_is_bit_identical_on_every_engine_and_worker_count(fmu_dir, tmp_path):
    spec = load_sweep(ROOT / "examples" / "sweep-small.toml", fmu_dir=fmu_dir)
    assert len(spec.runs) == 8
    tables = {}
    for label, engine, workers in (("local1", "local", 1), ("local2", "local", 2), ("dask2", "dask", 2)):
        summary = run_sweep(spec, tmp_path / label, engine=engine, workers=workers, progress=False, report=False)
        assert summary.ok == 8 and not summary.interrupted, label
        tables[label] = read_parquet(summary.parquet)
    ref = _exact(tables["local1"])
    assert all(math.isfinite(r["max_error_true_pct_x"]) for r in tables["local1"])
    assert len({r["worker"] for r in tables["local2"]}) == 2  # really two processes
    for label in ("local2", "dask2"):
        assert _exact(tables[label]) == ref, label
