"""numpy's BLAS on one thread, for the few products we make between Open3D's parallel calls.

OpenBLAS's worker threads spin for a while after every product it runs on several threads. On a 2-core
machine they then take the cores from the Open3D calls that follow (FPFH, normals, nearest neighbours):
after the feature matching's products those ran 25-30 % slower, and the alignment as a whole lost what the
matching gained (measured, bench/align.py's bunny cases; with OPENBLAS_NUM_THREADS=1 the loss went away).
Our products are small (a few thousand rows), and one thread runs them as fast.
"""

from __future__ import annotations

import contextlib
import threading

_lock = threading.Lock()
_controller = None


def one_thread():
    """A context in which numpy's BLAS runs on one thread (a no-op where threadpoolctl finds no BLAS)."""
    global _controller
    with _lock:
        if _controller is None:
            try:
                from threadpoolctl import ThreadpoolController

                _controller = ThreadpoolController()
            except Exception:  # threadpoolctl missing or unable to inspect this process: products as they are
                _controller = False
    if _controller is False:
        return contextlib.nullcontext()
    return _controller.limit(limits=1, user_api="blas")
