"""Benchmark: ns per standard normal, native (plant_model/c/s6d_rng.c) beside numpy 2.4.6.

Native: ``s6d_rng_fill_normal`` in the plant's blocks (NOISE_BLOCK × 6 = 1536 draws) and
``s6d_rng_standard_normal`` called once per draw (in C, tests/c_host/rng_loops.c); numpy:
``standard_normal(out=block)`` on the same block shape, and one ``standard_normal()`` call
per draw from Python. Same stream in all four (default_rng(seed)); best of ``repeats``.

``run() -> dict``; ``python bench/bench_rng.py`` prints it. A benchmark, never a timed
assertion.
"""

from __future__ import annotations

import ctypes
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "plant_model" / "c"
SOURCES = (C_DIR / "s6d_rng.c", ROOT / "tests" / "c_host" / "rng_loops.c")
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")
BLOCK = 256 * 6


class _Pcg64(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint64) for n in ("state_hi", "state_lo", "inc_hi", "inc_lo")]


def _best_ns(fn, n_draws: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        best = min(best, time.perf_counter_ns() - t0)
    return best / n_draws


def run(blocks: int = 2000, singles: int = 200_000, repeats: int = 5, seed: int = 20240601) -> dict:
    """ns per normal draw for the four ways (native fill, native single, numpy out=, numpy scalar)."""
    with tempfile.TemporaryDirectory(prefix="bench_rng_") as tmp:
        so = Path(tmp) / "librng.so"
        subprocess.run(["gcc", *CFLAGS, f"-I{C_DIR}", *map(str, SOURCES), "-o", str(so), "-lm"], check=True)
        lib = ctypes.CDLL(str(so))
    g = _Pcg64()
    gp = ctypes.byref(g)
    lib.s6d_rng_seed.argtypes = [ctypes.POINTER(_Pcg64), ctypes.c_uint64]
    lib.s6d_rng_seed(gp, seed)
    buf = np.empty(BLOCK)
    big = np.empty(blocks * BLOCK)
    fill, single, addr = lib.s6d_rng_fill_normal, lib.rngt_normals_single, buf.ctypes.data
    fill.argtypes = single.argtypes = [ctypes.POINTER(_Pcg64), ctypes.c_void_p, ctypes.c_size_t]

    def c_fill():
        for _ in range(blocks):
            fill(gp, addr, BLOCK)

    rng = np.random.default_rng(seed)
    nblock = np.empty((BLOCK // 6, 6))

    def np_fill():
        for _ in range(blocks):
            rng.standard_normal(out=nblock)

    def np_single():
        f = rng.standard_normal
        for _ in range(singles):
            f()

    n = blocks * BLOCK
    return {
        "native_fill_ns": _best_ns(c_fill, n, repeats),
        "native_single_ns": _best_ns(lambda: single(gp, big.ctypes.data, n), n, repeats),
        "numpy_out_block_ns": _best_ns(np_fill, n, repeats),
        "numpy_scalar_call_ns": _best_ns(np_single, singles, repeats),
        "block": BLOCK,
        "draws": n,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
