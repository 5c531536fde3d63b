"""numpy's BLAS on one thread while a registration runs between Open3D's parallel calls.

After every product that OpenBLAS runs on several threads (a transform applied to a cloud of tens of
thousands of points is one), its worker threads spin for a while. On a 2-core machine they take the cores
from the native calls that follow (FPFH, normals, nearest neighbours). The registration's own products are
small (rows of 3), and one thread runs them as fast (the gain on bench/align.py is in docs/benchmarks.md).

numpy's own OpenBLAS (the wheels' ``scipy_openblas``) is found among the libraries this process has
mapped and told directly (about 1 ms, once). Where it is not found (another BLAS, no ``/proc``), the
block runs as it is.

The setting is the process's: one registration (or several at once, in threads) holds it, and the count
numpy had is put back when the last one ends.
"""

from __future__ import annotations

import contextlib
import functools
import threading

_lock = threading.Lock()
_held = {"depth": 0, "before": 1}
_NAMES = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


@functools.cache
def _openblas():
    """(get, set) of numpy's OpenBLAS thread count, or None where it is not found."""
    import ctypes

    import numpy  # noqa: F401  (numpy loads its BLAS)

    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and ".so" in line})
    except OSError:
        return None
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in _NAMES:
            get, put = getattr(lib, get_name, None), getattr(lib, set_name, None)
            if get is not None and put is not None:
                return get, put
    return None


def blas_threads() -> int | None:
    """numpy's OpenBLAS thread count now (None where it is not found)."""
    found = _openblas()
    return None if found is None else int(found[0]())


@contextlib.contextmanager
def one_thread():
    """A block in which numpy's BLAS runs on one thread (nested and concurrent blocks share the setting)."""
    found = _openblas()
    if found is None:
        yield
        return
    get, put = found
    with _lock:
        if _held["depth"] == 0:
            _held["before"] = int(get())
            put(1)
        _held["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _held["depth"] -= 1
            if _held["depth"] == 0:
                put(_held["before"])


def single_blas(fn):
    """Decorator: ``fn`` runs inside :func:`one_thread`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with one_thread():
            return fn(*args, **kwargs)

    return wrapper
