"""numpy's BLAS on one thread, for the few products we make between Open3D's parallel calls.

OpenBLAS's worker threads spin for a while after every product it runs on several threads. On a 2-core
machine they then take the cores from the Open3D calls that follow (FPFH, normals, nearest neighbours):
after the feature matching's products those ran 25-30 % slower, and the alignment as a whole lost what the
matching gained (measured, bench/align.py's bunny cases; with OPENBLAS_NUM_THREADS=1 the loss went away).
Our products are small (a few thousand rows), and one thread runs them as fast.

numpy's own OpenBLAS (the wheels') is found among the libraries this process has mapped and told directly
(about 1 ms the first time); threadpoolctl, which knows every BLAS, is the fallback (16 ms to import and
inspect the process: a twentieth of a ``scanqc align``).
"""

from __future__ import annotations

import contextlib
import threading

_lock = threading.RLock()  # held for the whole block: two threads cannot interleave their set and restore
_state: dict = {}
_PREFIXES = ("scipy_openblas_", "openblas_")
_SUFFIXES = ("64_", "")


def _openblas():
    """(get, set) of numpy's OpenBLAS thread count, or None where it is not found."""
    import ctypes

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
        for p in _PREFIXES:
            for s in _SUFFIXES:
                get, put = getattr(lib, f"{p}get_num_threads{s}", None), getattr(lib, f"{p}set_num_threads{s}", None)
                if get is not None and put is not None:
                    return get, put
    return None


def _controller():
    if "how" not in _state:
        found = _openblas()
        if found is not None:
            _state["how"] = ("openblas", found)
        else:
            try:
                from threadpoolctl import ThreadpoolController

                _state["how"] = ("threadpoolctl", ThreadpoolController())
            except Exception:  # threadpoolctl missing or unable to inspect this process: products as they are
                _state["how"] = ("none", None)
    return _state["how"]


@contextlib.contextmanager
def one_thread():
    """A context in which numpy's BLAS runs on one thread (a no-op where no BLAS is found; numpy, loaded by then, has
    loaded its BLAS)."""

    with _lock:
        kind, how = _controller()
        if kind == "openblas":
            get, put = how
            before = int(get())
            put(1)
            try:
                yield
            finally:
                put(before)
        elif kind == "threadpoolctl":
            with how.limit(limits=1, user_api="blas"):
                yield
        else:
            yield
