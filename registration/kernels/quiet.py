"""Native libraries kept off the terminal: file descriptors 1 and 2 silenced while one runs (OpenCascade
prints its parse errors there; the error raised after says what went wrong, in one line)."""

from __future__ import annotations

import contextlib
import os


@contextlib.contextmanager
def native_quiet(on: bool):
    """Silence file descriptors 1 and 2 while a native reader runs (OpenCascade prints its parse
    errors there; the InputError raised after says what went wrong, in one line)."""
    if not on:
        yield
        return
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)
