"""numba, imported once for every compiled kernel, without paying for scipy.linalg at start-up, and its
threading layer chosen once.

numba's import checks that BLAS is there by importing ``scipy.linalg.cython_blas``, and importing that
submodule runs ``scipy/linalg/__init__.py`` first: most of numba's import time, in every command that uses a
kernel, for a package none of our kernels use. So, when scipy.linalg is not
loaded yet, its package is entered in ``sys.modules`` *uninitialised*: numba finds its compiled BLAS and
LAPACK submodules (the real ones, by the real ``__path__``), and the package's own ``__init__`` runs the
first time anything asks it for a name (``from scipy.linalg import eigh``, ``scipy.linalg.solve``), in the
same module object, so everything after sees scipy.linalg exactly as a plain import gives it.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
import types


class _Deferred(types.ModuleType):
    """A package whose ``__init__`` runs on the first name looked up in it that it does not have yet."""

    def _scanqc_load(self) -> None:
        d = self.__dict__
        with d["_scanqc_lock"]:
            if d.get("_scanqc_state") == "deferred":
                d["_scanqc_state"] = "running"  # names it lacks while its own __init__ runs are plain misses
                try:
                    self.__spec__.loader.exec_module(self)
                except BaseException:
                    d["_scanqc_state"] = "deferred"
                    raise
                d["_scanqc_state"] = "done"

    def __getattr__(self, name: str):
        # the import system's own probes (dunders) are answered as for any module; ``__all__`` (``import *``)
        # and every other name load the package first
        if (name.startswith("__") and name != "__all__") or self.__dict__.get("_scanqc_state") != "deferred":
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        self._scanqc_load()
        return getattr(self, name)

    def __dir__(self):
        if self.__dict__.get("_scanqc_state") == "deferred":
            self._scanqc_load()
        return sorted(self.__dict__)


def defer_package(name: str) -> bool:
    """Enter package ``name`` in ``sys.modules`` with its ``__init__`` deferred (see the module's
    docstring); False, and nothing done, when it is loaded already or cannot be found."""
    if name in sys.modules:
        return False
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return False
    if spec is None or spec.loader is None or spec.submodule_search_locations is None:
        return False
    mod = _Deferred(name)
    mod.__spec__ = spec
    mod.__loader__ = spec.loader
    mod.__path__ = list(spec.submodule_search_locations)
    mod.__package__ = name
    mod.__file__ = spec.origin
    mod.__dict__["_scanqc_state"] = "deferred"
    mod.__dict__["_scanqc_lock"] = threading.RLock()
    sys.modules[name] = mod
    parent, _, child = name.rpartition(".")
    if parent:
        setattr(sys.modules[parent], child, mod)
    return True


if "numba" not in sys.modules:
    try:
        import scipy  # noqa: F401  (the parent package, whose own __init__ is light)

        defer_package("scipy.linalg")
    except ImportError:
        pass

import numba as nb  # noqa: E402

# The parallel kernels' threads: OpenMP's (a launch costs 2-4 us here; numba's own workqueue 0.1-0.9 ms, the
# fixed cost of a small comparison or a grid), or the workqueue where no OpenMP runtime is found; never a TBB
# probe (and its warning on machines with an old TBB). A layer the user names wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    nb.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
    nb.config.THREADING_LAYER = "default"

__all__ = ["nb", "defer_package"]
