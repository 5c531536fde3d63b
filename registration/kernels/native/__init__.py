"""Small C kernels, built by ``scripts/setup.sh`` (``python -m scanqc.registration.kernels.native``) and loaded
through ctypes
(about 1 ms: numba's import costs 0.3 s of a command, Open3D's 0.25-0.40 s). Where a kernel's library is not
built (no compiler), :func:`kernel` says None and its caller computes the same in numpy."""

from __future__ import annotations

import ctypes
import functools
import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = {"fpfh": "fpfh.c", "normals": "normals.c"}


def library(name: str) -> Path:
    return HERE / f"_{name}.so"


@functools.cache
def kernel(name: str):
    """The C library ``name`` (ctypes), or None where it is not built or does not load."""
    path = library(name)
    src = HERE / SOURCES[name]
    if not path.exists() or (src.exists() and src.stat().st_mtime > path.stat().st_mtime):
        return None  # not built, or older than its source: the numpy path, never a stale kernel
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        return None


def build(cc: str = "cc") -> list[str]:
    """Compile every kernel next to its source; the names built."""
    built = []
    for name, src in SOURCES.items():
        cmd = [cc, "-O3", "-fopenmp", "-fPIC", "-shared", "-o", str(library(name)), str(HERE / src), "-lm"]
        subprocess.run(cmd, check=True)
        built.append(name)
    return built
