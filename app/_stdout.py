"""Keep stdout clean for machine-readable output: native libraries (Open3D's C++ side) may write
to file descriptor 1 directly, so while the pipeline runs fd 1 is pointed at stderr."""

from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def stdout_to_stderr():
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
