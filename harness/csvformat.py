"""A block of doubles as CSV text, every value as ``repr`` writes it, in C (``c/s6d_csv.c``).

``repr`` gives a double's shortest round-trip digits, but at ~1 µs a value it made the
CSV recorder the largest cost of a run. ``c/s6d_csv.c`` lays out Ryu's shortest digits
(``c/ryu/``, Boost Software License) exactly as ``repr`` does, a few tens of ns a value.
It is compiled with gcc on first use into the user cache folder (one file per source
hash) and loaded with ctypes, which releases the GIL during the call. Without gcc
:func:`formatter` is None and :class:`harness.timeseries.CsvWriter` uses Arrow's CSV
writer (also shortest round-trip digits, laid out its own way: ``50``, ``1e-7``).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

__all__ = ["RowFormatter", "formatter", "library_path", "SOURCE"]

C_DIR = Path(__file__).resolve().parent / "c"
SOURCE = C_DIR / "s6d_csv.c"
_LOCK = threading.Lock()
_CACHE: dict[str, tuple[ctypes._CFuncPtr, int] | None] = {}


def _sources() -> list[Path]:
    return [SOURCE, *sorted((C_DIR / "ryu").glob("*.[ch]"))]


def library_path() -> Path:
    """Where the compiled formatter lives: the user cache folder, named by the sources' hash."""
    from platformdirs import user_cache_dir

    h = hashlib.sha256()
    for p in _sources():
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return Path(user_cache_dir("stage6dof")) / f"s6d_csv-{h.hexdigest()[:16]}.so"


def _compile(target: Path) -> None:
    gcc = shutil.which("gcc")
    if gcc is None:
        raise OSError("gcc not found")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    cmd = [gcc, "-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-I", str(C_DIR), "-o", tmp, str(SOURCE)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise OSError(f"gcc failed: {proc.stderr[-2000:]}")
    os.replace(tmp, target)  # atomic: concurrent processes see a whole library or none


class RowFormatter:
    """Formats blocks into its own reusable buffer (one per writer: not shared between threads)."""

    def __init__(self, fn: ctypes._CFuncPtr, width: int) -> None:
        self._fn = fn
        self._width = width
        self._buf = np.empty(0, dtype=np.uint8)

    def __call__(self, block: np.ndarray) -> memoryview:
        """The rows of a float64 block as CSV lines (``repr`` layout); valid until the next call."""
        b = np.asfortranarray(block, dtype=np.float64)
        nrows, ncols = b.shape
        need = nrows * ncols * self._width
        if self._buf.size < need:
            self._buf = np.empty(need, dtype=np.uint8)
        n = self._fn(b.ctypes.data, nrows, ncols, nrows, self._buf.ctypes.data)
        return memoryview(self._buf)[:n]


def _load() -> tuple[ctypes._CFuncPtr, int] | None:
    try:
        path = library_path()
        if not path.exists():
            _compile(path)
        lib = ctypes.CDLL(str(path))
    except OSError:
        return None
    fn = lib.s6d_csv_rows
    fn.restype = ctypes.c_size_t
    fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_void_p]
    return fn, int(lib.s6d_csv_max_value())


def formatter() -> RowFormatter | None:
    """A formatter on the C library (compiled once per source version), or None where it cannot be built."""
    with _LOCK:
        if "lib" not in _CACHE:
            _CACHE["lib"] = _load()
        lib = _CACHE["lib"]
    return None if lib is None else RowFormatter(*lib)
