"""The master's stepping loop in C (``c/s6d_cosim.c``), the Python loop's twin (docs/interfaces.md §1).

The Python loop (:mod:`harness.stepping`) spends ~1 µs per FMI call and ~3 µs per
recorded row in the interpreter; with native FMUs that is most of a step. The C loop
makes the same calls in the same order on the same buffers — each instance describes
its own calls (``c_step``, ``c_vector`` of :mod:`harness.fmu_base`'s protocol: FMI 2.0
or FMI 3.0 function pointers of its binary, its component, value references and
buffers), so one plan runs FMI 2.0, FMI 3.0 and mixed systems — and writes each
recorded row straight into the recorder's current block (:meth:`Recorder.slots`).
Python is entered once per block of rows (at most :data:`CHUNK_STEPS` steps), to hand a
full block to the sinks and update the progress bar; the first status above Warning
ends the call and is raised as the Python loop raises it (the same component, call,
time, status and log).

:func:`build` compiles it (``make fmus``, ``stage6dof build``; ``python -m
stage6dof.harness.cosim_c``) with gcc into the user cache folder, one file per hash of
the source and flags; :func:`library` loads it with ``ctypes.CDLL``, which releases the
GIL during the call — the Python FMUs' binary takes the GIL for each FMI call, and the
recorder's writer thread runs meanwhile. A library missing at first use is compiled
then (a note says so, once); without gcc :func:`library` is None and the master keeps
the Python loop.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from ctypes import POINTER, Structure, byref, c_double, c_int, c_longlong, c_size_t, c_void_p
from pathlib import Path
from typing import Any

from .errors import FmuCallError, HarnessError
from .recorder import Recorder
from .stepping import DiscreteFetch, Wired

__all__ = ["CLoop", "build", "library", "unavailable", "library_path", "SOURCE", "CHUNK_STEPS"]

C_DIR = Path(__file__).resolve().parent / "c"
SOURCE = C_DIR / "s6d_cosim.c"
FLAGS = ("-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-fPIC", "-fvisibility=hidden")
CHUNK_STEPS = 4096  # steps per call at most: Ctrl-C and the progress bar are seen at least this often
BAD_PLAN = 101  # s6d_cosim_run's refusal of a plan outside its bounds (S6D_BAD_PLAN)
_LOCK = threading.Lock()
_CACHE: dict[str, Any] = {}


class _Vec(Structure):
    _fields_ = [
        ("call", c_void_p),
        ("vr", c_void_p),
        ("n_vr", c_size_t),
        ("full", c_void_p),
        ("n_values", c_size_t),
        ("buf", c_void_p),
        ("pos", POINTER(c_size_t)),
        ("n", c_size_t),
        ("elem", c_int),
    ]


class _Comp(Structure):
    _fields_ = [
        ("fmi", c_int),
        ("component", c_void_p),
        ("do_step", c_void_p),
        ("vec_in", _Vec),
        ("vec_out", _Vec),
        ("copy_to", POINTER(c_size_t)),
        ("copy_from", POINTER(c_void_p)),
        ("n_copies", c_size_t),
        ("time", c_double),
    ]


class _Fetch(Structure):
    _fields_ = [("comp", c_size_t), ("vec", _Vec)]


class _Copy(Structure):
    _fields_ = [("src", c_void_p), ("bytes", c_size_t), ("block", c_void_p), ("stride", c_size_t)]


class _Plan(Structure):
    _fields_ = [
        ("comps", POINTER(_Comp)),
        ("n_comps", c_size_t),
        ("jacobi", c_int),
        ("record", c_int),
        ("t0", c_double),
        ("h", c_double),
        ("every", c_longlong),
        ("fetches", POINTER(_Fetch)),
        ("n_fetches", c_size_t),
        ("copies", POINTER(_Copy)),
        ("n_row_copies", c_size_t),
        ("times", POINTER(c_double)),
    ]


class _Result(Structure):
    _fields_ = [
        ("steps_done", c_longlong),
        ("rows", c_longlong),
        ("status", c_int),
        ("call", c_int),
        ("comp", c_longlong),
        ("fetch", c_longlong),
    ]


_LAYOUT = (_Comp, _Fetch, _Copy, _Plan, _Result, _Vec)  # s6d_cosim_layout(0 … 5)


# --- the library -------------------------------------------------------------------------
def library_path() -> Path:
    """Where the compiled loop lives: the user cache folder, named by the hash of source and flags."""
    from platformdirs import user_cache_dir

    h = hashlib.sha256(SOURCE.read_bytes() + "\0".join(FLAGS).encode())
    return Path(user_cache_dir("stage6dof")) / f"s6d_cosim-{h.hexdigest()[:16]}.so"


def _compile(target: Path) -> None:
    gcc = shutil.which("gcc")
    if gcc is None:
        raise OSError("gcc not found")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    proc = subprocess.run([gcc, *FLAGS, "-shared", "-o", tmp, str(SOURCE)], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise OSError(f"gcc failed: {proc.stderr[-2000:]}")
    os.replace(tmp, target)  # atomic: concurrent processes see a whole library or none


def build() -> Path:
    """Compile the loop (if this source and these flags are not compiled yet); its path.
    Raises :class:`HarnessError` (one line) where it cannot be compiled."""
    path = library_path()
    if not path.exists():
        try:
            _compile(path)
        except OSError as exc:
            raise HarnessError(f"the C loop cannot be built ({' '.join(str(exc).split())[:300]})") from None
    return path


def _load() -> tuple[Any, str | None]:
    try:
        path = library_path()
        if not path.exists():
            print("note: the C stepping loop was not built (make fmus, stage6dof build): compiling it now",
                  file=sys.stderr, flush=True)  # fmt: skip
            _compile(path)
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        return None, f"the C loop cannot be built ({' '.join(str(exc).split())[:300]})"
    lib.s6d_cosim_layout.restype = c_size_t
    lib.s6d_cosim_layout.argtypes = [c_int]
    for i, struct in enumerate(_LAYOUT):
        if lib.s6d_cosim_layout(i) != ctypes.sizeof(struct):
            return None, f"the C loop's {struct.__name__} layout does not match its ctypes twin"
    fn = lib.s6d_cosim_run
    fn.restype = c_int
    fn.argtypes = [POINTER(_Plan), c_longlong, c_longlong, c_longlong, c_longlong, POINTER(_Result)]
    return fn, None


def _cached() -> tuple[Any, str | None]:
    with _LOCK:
        if "lib" not in _CACHE:
            _CACHE["lib"] = _load()
        return _CACHE["lib"]


def library() -> Any:
    """``s6d_cosim_run`` (compiled once per source version), or None where it cannot be built."""
    return _cached()[0]


def unavailable() -> str | None:
    """Why the C loop cannot run here (None: it can)."""
    return _cached()[1]


# --- the plan ----------------------------------------------------------------------------
def _vec(inst: Any, role: str, ref: Any, buf: Any, keep: list) -> tuple[_Vec, str]:
    """One call's struct from the instance's own description of it, and the call's name."""
    v, name = inst.c_vector(role, ref, buf)
    keep += [ref, buf, v.pos]
    pos = ctypes.cast(v.pos, POINTER(c_size_t)) if v.pos is not None else POINTER(c_size_t)()
    return _Vec(v.call, v.vr, v.n_vr, v.full, v.n_values, v.buf, pos, v.n, v.elem), name


def _comp(w: Wired, keep: list) -> tuple[_Comp, tuple[str, str, str]]:
    """One component's struct and its calls' names; ``keep`` holds the arrays it points into."""
    fmi, component, do_step = w.inst.c_step()
    vin, set_name = _vec(w.inst, "set_real", w.in_vr, w.in_buf, keep)
    vout, get_name = _vec(w.inst, "get_real", w.out_vr, w.out_buf, keep)
    to = (c_size_t * len(w.sources))(*(i for i, _, _ in w.sources))
    src = (c_void_p * len(w.sources))(*(ctypes.addressof(b) + j * ctypes.sizeof(c_double) for _, b, j in w.sources))
    keep += [to, src]
    comp = _Comp(
        fmi, component, do_step, vin, vout,
        ctypes.cast(to, POINTER(c_size_t)), ctypes.cast(src, POINTER(c_void_p)), len(w.sources), w.inst.time,
    )  # fmt: skip
    return comp, (set_name, w.inst.CALL_NAMES["do_step"], get_name)


class CLoop:
    """The C loop over ``order`` (components without input functions or non-Real inputs, of
    either FMI version), the recorded discrete ``fetchers`` and ``recorder`` (None: no rows)."""

    def __init__(
        self,
        order: list[Wired],
        jacobi: bool,
        fetchers: list[DiscreteFetch],
        recorder: Recorder | None,
        steps: tuple[float, float, int],
    ) -> None:
        t0, h, every = steps
        self._run = library()
        self.order, self.recorder = order, recorder
        self._keep: list = []
        built = [_comp(w, self._keep) for w in order]
        self._comps = (_Comp * len(order))(*(c for c, _ in built))
        self._names = [names for _, names in built]
        index = {id(w.inst): i for i, w in enumerate(order)}
        self.fetchers = fetchers if recorder is not None else []
        fetches = []
        self._fetch_names = []
        for f in self.fetchers:
            vec, name = _vec(f.inst, f.kind, f.vr, f.buf, self._keep)
            fetches.append(_Fetch(index[id(f.inst)], vec))
            self._fetch_names.append(name)
        self._fetches = (_Fetch * len(fetches))(*fetches)
        copies, times = [], None
        if recorder is not None:
            _, times_arr, blocks = recorder.slots()
            copies = [
                _Copy(ctypes.addressof(b), ctypes.sizeof(b), raw.ctypes.data, raw.strides[0]) for raw, b in blocks
            ]
            times = times_arr.ctypes.data_as(POINTER(c_double))
        self._copies = (_Copy * len(copies))(*copies)
        self._plan = _Plan(
            self._comps, len(order), int(jacobi), int(recorder is not None), t0, h, every,
            self._fetches, len(fetches), self._copies, len(copies), times,
        )  # fmt: skip
        self._result = _Result()

    def _block(self, k: int, n_steps: int) -> _Result:
        """One call: from step k until the block is full, CHUNK_STEPS steps or the end."""
        rec = self.recorder
        row0 = rec.slots()[0] if rec is not None else 0
        cap = rec.block_rows - row0 if rec is not None else 0
        r = self._result
        self._run(byref(self._plan), k, min(n_steps, k + CHUNK_STEPS), row0, cap, byref(r))
        for w, c in zip(self.order, self._comps, strict=True):
            w.inst.time = c.time
        if rec is not None and r.rows:
            rec.wrote(r.rows)
        return r

    def _failure(self, r: _Result) -> Exception:
        if r.status == BAD_PLAN:  # the master checks every bound first: this is a bug, said as one
            raise RuntimeError("the C loop refused its plan (a bound the master should have checked)")
        if r.call < 3:
            return self.order[r.comp].inst.failure(self._names[r.comp][r.call], r.status)
        return self.fetchers[r.fetch].inst.failure(self._fetch_names[r.fetch], r.status)

    def run(self, n_steps: int, bar: Any = None) -> tuple[int, float]:
        """Steps 0 … n_steps − 1; returns (steps done, wall seconds). A failure (or Ctrl-C)
        carries ``steps_done`` and ``wall_s`` on the exception, as in the Python loop."""
        for w, c in zip(self.order, self._comps, strict=True):
            c.time = w.inst.time
        wall_start = time.perf_counter()
        k = 0
        try:
            while k < n_steps:
                r = self._block(k, n_steps)
                if bar is not None and r.steps_done // 1000 > k // 1000:
                    bar.update(1000 * (r.steps_done // 1000 - k // 1000))
                if r.status:
                    k = r.steps_done
                    raise self._failure(r)
                k = r.steps_done
        except (FmuCallError, KeyboardInterrupt) as exc:
            exc.steps_done = k  # type: ignore[attr-defined]
            exc.wall_s = time.perf_counter() - wall_start  # type: ignore[attr-defined]
            raise
        return k, time.perf_counter() - wall_start


if __name__ == "__main__":  # python -m stage6dof.harness.cosim_c: what make fmus runs
    try:
        print(build())
    except HarnessError as exc:
        raise SystemExit(f"error: {exc}") from None
