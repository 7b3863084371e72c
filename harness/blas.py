"""One BLAS/OpenMP thread in every process that runs or scores co-simulations (docs/interfaces.md §4).

A multi-threaded BLAS splits a matrix product among its threads, and the split changes
the order of the additions: the same run gives numbers that differ in the last bits
with the thread count (a Dask worker's nanny starts its workers with one BLAS thread, a
local process inherits the machine's default). Our matrices are small, so one thread
costs nothing and makes a run's numbers independent of where it runs.

- :func:`pin_environment` sets ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, … to 1:
  it holds for libraries loaded afterwards and for every child process (the local pool's
  workers, a LocalCluster's). The entry points (``stage6dof``, ``python -m
  stage6dof.harness``) call it before numpy loads.
- :func:`pin_loaded` sets the thread count of the OpenBLAS libraries already loaded in
  this process to 1 through their own ``set_num_threads`` (for a host that imported numpy
  first: a test, a notebook, a Dask worker started without a nanny).
- :func:`pin` does both; :func:`loaded_blas_threads` reports what the loaded libraries use.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

__all__ = ["THREAD_VARIABLES", "pin", "pin_environment", "pin_loaded", "loaded_blas_threads"]

THREAD_VARIABLES = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)
_SET = (
    "openblas_set_num_threads",
    "scipy_openblas_set_num_threads",
    "scipy_openblas_set_num_threads64_",
    "openblas_set_num_threads64_",
)
_GET = (
    "openblas_get_num_threads",
    "scipy_openblas_get_num_threads",
    "scipy_openblas_get_num_threads64_",
    "openblas_get_num_threads64_",
)


def pin_environment() -> None:
    """Every BLAS/OpenMP thread-count variable set to 1 (this process's later loads, its children)."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries mapped into this process (Linux: /proc/self/maps)."""
    try:
        lines = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        return []
    paths = {line.split()[-1] for line in lines if "openblas" in line.rsplit("/", 1)[-1].lower()}
    return sorted(p for p in paths if p.startswith("/"))


def _function(lib: ctypes.CDLL, names: tuple[str, ...]) -> ctypes._CFuncPtr | None:
    for name in names:
        fn = getattr(lib, name, None)
        if fn is not None:
            return fn
    return None


def _threads(lib: ctypes.CDLL) -> int | None:
    get = _function(lib, _GET)
    if get is None:
        return None
    get.restype, get.argtypes = ctypes.c_int, []
    return int(get())


def pin_loaded() -> dict[str, int]:
    """Set every loaded OpenBLAS to one thread; returns {library: threads now}."""
    out: dict[str, int] = {}
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        put = _function(lib, _SET)
        if put is None:
            continue
        put.restype, put.argtypes = None, [ctypes.c_int]
        put(1)
        threads = _threads(lib)
        out[Path(path).name] = -1 if threads is None else threads
    return out


def loaded_blas_threads() -> dict[str, int]:
    """{library: thread count} of the OpenBLAS libraries loaded in this process."""
    out: dict[str, int] = {}
    for path in _loaded_openblas():
        try:
            threads = _threads(ctypes.CDLL(path))
        except OSError:
            continue
        if threads is not None:
            out[Path(path).name] = threads
    return out


def pin() -> dict[str, int]:
    """:func:`pin_environment` and :func:`pin_loaded`."""
    pin_environment()
    return pin_loaded()
