"""Where the runs execute: a local process pool (default) or a Dask cluster.

Both engines take the same :class:`~harness.sweep.spec.RunInputs` and yield
``(run, row)`` as runs finish, in any order; a row is what
:func:`harness.sweep.runner.execute` returns. Every run is a co-simulation in a worker
*process* (one Python FMU set and one GIL per process).

- :class:`LocalEngine`: ``concurrent.futures.ProcessPoolExecutor`` (spawned workers,
  Ctrl-C ignored in them, each dies with its parent). A worker that dies (a crash in
  an FMU) breaks the pool: the runs in flight are retried once in a fresh pool, and a
  run that breaks it again becomes an error row.
- :class:`DaskEngine`: ``distributed.Client`` on ``address`` (``tcp://host:8786``), or a
  ``LocalCluster(processes=True, n_workers=workers, threads_per_worker=1)`` started and
  closed by the engine. The workers need this project installed and the FMUs at the
  same ``fmu_dir`` path (a shared file system).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from .runner import execute, worker_init
from .spec import RunInputs, SweepError

__all__ = ["LocalEngine", "DaskEngine", "make_engine", "ENGINES"]

ENGINES = ("local", "dask")


def _crash_row(run: RunInputs, reason: str) -> dict[str, Any]:
    return {"run_id": run.run_id, "status": "error", "error": reason, "steps": 0, "sim_time_s": 0.0}


class LocalEngine:
    """A pool of ``workers`` local processes."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise SweepError(f"--workers {workers} must be >= 1")
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        ctx = multiprocessing.get_context("spawn")
        return ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=worker_init)

    def run(self, runs: Sequence[RunInputs], fmu_dir: str | Path) -> Iterator[tuple[RunInputs, dict[str, Any]]]:
        """Yield ``(run, row)`` as runs finish; at most ``2 × workers`` in flight."""
        queue = list(reversed(runs))
        strikes: dict[str, int] = {}
        self._pool = self._new_pool()
        flight: dict[Future, RunInputs] = {}
        while queue or flight:
            while queue and len(flight) < 2 * self.workers:
                run = queue.pop()
                flight[self._pool.submit(execute, run, str(fmu_dir))] = run
            done, _ = wait(list(flight), return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                run = flight.pop(fut)
                try:
                    yield run, fut.result()
                except BrokenProcessPool:
                    broken = True
                    strikes[run.run_id] = strikes.get(run.run_id, 0) + 1
                    if strikes[run.run_id] >= 2:
                        yield run, _crash_row(run, "a worker process died during this run (twice)")
                    else:
                        queue.append(run)
            if broken:
                for fut, run in list(flight.items()):  # the other runs in flight died with the pool too
                    queue.append(run)
                    flight.pop(fut)
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new_pool()

    def close(self, kill: bool = False) -> None:
        """Shut the pool down; ``kill`` stops runs in flight (Ctrl-C)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if kill:
            for proc in list(getattr(pool, "_processes", {}).values()):  # no public API for this
                proc.kill()
        pool.shutdown(wait=not kill, cancel_futures=True)


class DaskEngine:
    """Runs on a Dask cluster: ``address``, or a LocalCluster of ``workers`` processes."""

    name = "dask"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise SweepError("--engine dask needs dask and distributed: pip install -e '.[sweep]'") from exc
        self.address = address
        self.cluster = None
        try:
            if address:
                self.client = Client(address, timeout="20s")
            else:
                n = int(workers or os.cpu_count() or 1)
                if n < 1:
                    raise SweepError(f"--workers {workers} must be >= 1")
                self.cluster = LocalCluster(n_workers=n, processes=True, threads_per_worker=1, dashboard_address=None)
                self.client = Client(self.cluster)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from exc
        self.workers = len(self.client.scheduler_info().get("workers", {}))
        self._futures: list[Any] = []

    def run(self, runs: Sequence[RunInputs], fmu_dir: str | Path) -> Iterator[tuple[RunInputs, dict[str, Any]]]:
        """Submit every run, yield ``(run, row)`` as they finish."""
        from distributed import as_completed

        by_key = {}
        for run in runs:
            fut = self.client.submit(execute, run, str(fmu_dir), key=f"stage6dof-run-{run.run_id}", pure=False)
            by_key[fut.key] = run
            self._futures.append(fut)
        for fut in as_completed(self._futures):
            run = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # KilledWorker, lost connection …: one error row
                row = _crash_row(run, f"{type(exc).__name__}: {exc}")
            fut.release()
            yield run, row

    def close(self, kill: bool = False) -> None:
        """Cancel what is left, close the client (and the LocalCluster the engine started)."""
        if self._futures:
            try:
                self.client.cancel(self._futures)
            except Exception:  # closing must not mask the sweep's own state
                pass
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_engine(name: str, workers: int | None = None, address: str | None = None) -> LocalEngine | DaskEngine:
    """The engine named ``local`` or ``dask``."""
    if name == "local":
        if address:
            raise SweepError("--address needs --engine dask")
        return LocalEngine(workers)
    if name == "dask":
        return DaskEngine(address, workers)
    raise SweepError(f"--engine {name!r} is not one of {', '.join(ENGINES)}")
