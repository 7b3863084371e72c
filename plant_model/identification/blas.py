"""One BLAS thread while the fit runs: its products are tall and thin (samples × a few dozen bases).

OpenBLAS's threads wait for each other by spinning; on a machine whose cores are busy with
other work one of them is descheduled and the product stalls (a 438 000 × 30 Gram matrix:
0.07 s on one thread, 3.3 s on two on the 2-core reference machine under load), while a
second thread buys little for such shapes. :func:`single_threaded` sets the thread count of
the OpenBLAS builds that numpy and scipy bundle (``threadpoolctl`` when it is installed,
else their ``*_set_num_threads`` entry points through ctypes) and restores it afterwards;
where neither is found it changes nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Iterator

__all__ = ["single_threaded"]

# (library folder next to the package, getter, setter) of the wheels' bundled OpenBLAS builds
_BUNDLED = (
    ("numpy", "numpy.libs", "scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy", "scipy.libs", "scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
)


def _controls() -> list[tuple[object, object]]:
    out = []
    for package, folder, get, put in _BUNDLED:
        try:
            module = __import__(package)
        except ImportError:  # pragma: no cover - both are dependencies
            continue
        base = os.path.dirname(os.path.dirname(module.__file__))
        for path in glob.glob(os.path.join(base, folder, "libscipy_openblas*.so")):
            try:
                lib = ctypes.CDLL(path)
                getter, setter = getattr(lib, get), getattr(lib, put)
            except (OSError, AttributeError):
                continue
            getter.restype = ctypes.c_int
            setter.argtypes = [ctypes.c_int]
            out.append((getter, setter))
    return out


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """BLAS on one thread inside the block (module docstring)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:  # pragma: no cover - not installed here
        with threadpool_limits(limits=1, user_api="blas"):
            yield
        return
    controls = _controls()
    saved = [getter() for getter, _ in controls]
    for _, setter in controls:
        setter(1)
    try:
        yield
    finally:
        for (_, setter), n in zip(controls, saved, strict=True):
            setter(n)
