"""Sweeps: thousands of co-simulations for robustness and tuning (``stage6dof sweep``).

Modules: :mod:`~harness.sweep.spec` (the sweep file, validation, expansion into runs),
:mod:`~harness.sweep.draws` (Monte Carlo distributions), :mod:`~harness.sweep.runner`
(one run in a worker process), :mod:`~harness.sweep.engines` (local process pool, Dask),
:mod:`~harness.sweep.results` (runs.csv / runs.parquet), :mod:`~harness.sweep.report`
(report.md and PNGs), :mod:`~harness.sweep.driver` (resume, dispatch, record) and
:mod:`~harness.sweep.cli`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SweepError", "SweepSpec", "SweepSummary", "load_sweep", "parse_sweep", "run_sweep"]


def __getattr__(name: str) -> Any:
    """Lazy exports: ``stage6dof --help`` does not import the sweep machinery."""
    if name in ("SweepSummary", "run_sweep"):
        from . import driver

        return getattr(driver, name)
    if name in ("SweepError", "SweepSpec", "load_sweep", "parse_sweep"):
        from . import spec

        return getattr(spec, name)
    raise AttributeError(f"module 'harness.sweep' has no attribute {name!r}")
