"""numba's compiled kernels, found after installation even where the package is read-only.

numba caches a ``cache=True`` kernel in the ``__pycache__`` beside its module when that folder is
writable, else in the user's cache folder (or ``NUMBA_CACHE_DIR``), where a read-only install (a
system site-packages, a container image) has nothing: every user's first command would compile
for seconds. :func:`warm` compiles every kernel once (``scripts/setup.sh`` runs it after
installing); :func:`find_shipped` copies the cache files shipped beside a read-only module into
the folder numba will look in, before the kernels load.
"""

from __future__ import annotations

import os
import shutil
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

A = TypeVar("A")
B = TypeVar("B")

# One parallel kernel at a time in a process: numba's workqueue threading layer (the fallback where no
# OpenMP runtime is found) aborts the whole process when two Python threads launch parallel kernels at
# once (two UI tabs inspecting, the UI's warm-up beside a tab's job, a CSV written on a thread beside a
# measurement); with OpenMP's, two launches at once would only put four threads on two cores.
PARALLEL = threading.RLock()
SERIAL_BELOW = 200_000  # rows under which :func:`launch` runs a kernel on the calling thread alone


_SIDE = threading.local()  # .inside: this thread runs the second of :func:`side_by_side`'s two, under its lock


@contextmanager
def launch(rows: int) -> Iterator[None]:
    """One parallel launch at a time (:data:`PARALLEL`), on the calling thread alone for fewer than
    :data:`SERIAL_BELOW` rows: at that size a second thread gains nothing (a 40,000-point grid: 0.85 ms on two,
    0.92 on one) and the launch waits for a worker the host may have descheduled (its 90th percentile 2.3
    against 1.0 ms on a busy hour). The second of :func:`side_by_side`'s two runs under the first's lock."""
    if getattr(_SIDE, "inside", False):
        yield
        return
    with PARALLEL:
        if rows >= SERIAL_BELOW:
            yield
            return
        import numba

        before = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            yield
        finally:
            numba.set_num_threads(before)


def side_by_side(first: Callable[[], A], second: Callable[[], B]) -> tuple[A, B]:
    """(first(), second()), the two at once on two threads, each on one of numba's threads (two small grids: the
    bunny's epochs' grids and spacings in 3.2 against 5.8 ms one after the other), where the threading layer
    takes launches from two threads at once (OpenMP's) and numba has two threads or more; one after the other
    elsewhere (the workqueue aborts the process). For work whose kernels release the GIL (``nogil``) and launch
    through :func:`launch`; the first exception of the two, in their order, is raised."""
    import numba

    with PARALLEL:
        if _layer() != "omp" or numba.get_num_threads() < 2 or getattr(_SIDE, "inside", False):
            return first(), second()  # (a layer that aborts, one thread asked for, or inside a side by side)
        box: dict = {}

        def run() -> None:
            _SIDE.inside = True
            numba.set_num_threads(1)
            try:
                box["value"] = second()
            except BaseException as exc:  # (raised on the calling thread, after the first)
                box["error"] = exc

        helper = threading.Thread(target=run, name="scanqc-side-by-side", daemon=True)
        before = numba.get_num_threads()
        numba.set_num_threads(1)
        helper.start()
        try:
            a = first()
        finally:
            numba.set_num_threads(before)
            helper.join()
        if "error" in box:
            raise box["error"]
        return a, box["value"]


def _layer() -> str | None:
    """numba's threading layer, started if it is not yet (None where it cannot be told)."""
    import numba

    try:
        return numba.threading_layer()
    except ValueError:  # (no parallel kernel launched yet in this process)
        try:
            from numba.np.ufunc.parallel import _launch_threads

            _launch_threads()
            return numba.threading_layer()
        except Exception:
            return None


def _numba_folder(py_file: str) -> Path:
    """Where numba caches a kernel of ``py_file`` when the module's own folder is not writable."""
    from numba.core import caching, config

    def probe():  # numba's locators read only the function's first line number
        return None

    if config.CACHE_DIR:
        return Path(caching.UserProvidedCacheLocator(probe, py_file).get_cache_path())
    return Path(caching.UserWideCacheLocator(probe, py_file).get_cache_path())


def find_shipped(py_file: str) -> int:
    """Copy ``py_file``'s shipped cache files (``__pycache__/<module>.*.nbi|nbc``) to numba's fallback
    folder when the module's folder cannot be written; returns how many were copied (0 when the
    install is writable, nothing was shipped, or they are there already). When no cache folder can
    be written at all (numba would then refuse to import the kernels), a temporary one is used."""
    here = Path(py_file).parent
    src = here / "__pycache__"
    if os.access(src if src.is_dir() else here, os.W_OK):
        return 0
    try:
        dst = _writable(_numba_folder(py_file))
    except OSError:
        import tempfile

        from numba.core import config

        config.CACHE_DIR = tempfile.mkdtemp(prefix="scanqc-numba-")
        dst = _writable(_numba_folder(py_file))
    n = 0
    for f in src.glob(f"{Path(py_file).stem}.*.nb[ic]") if src.is_dir() else ():
        target = dst / f.name
        try:
            if not target.exists() or target.stat().st_mtime < f.stat().st_mtime:
                shutil.copy2(f, target)
                n += 1
        except OSError:  # that one compiles, as it would have anyway
            continue
    return n


def _writable(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    if not os.access(d, os.W_OK):
        raise OSError(f"{d} is not writable")
    return d
