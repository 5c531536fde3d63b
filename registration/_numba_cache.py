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
from pathlib import Path

# One parallel kernel at a time in a process: numba's workqueue threading layer (ours: no TBB probe)
# aborts the whole process when two Python threads launch parallel kernels at once (two UI tabs
# inspecting, the UI's warm-up beside a tab's job, a CSV written on a thread beside a measurement).
PARALLEL = threading.RLock()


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


def warm() -> dict[str, int]:
    """Compile (or load) every kernel with the types real use gives them: a signed distance on a
    small closed mesh, a few rows of the deviations CSV. Returns each kernel's cache misses in this
    process (0: loaded, not compiled)."""
    import numpy as np

    from . import _nearest
    from .deviation import Surface
    from .geometry import Mesh
    from .io import _fixed

    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    Surface(Mesh(V, F, "warm")).signed_distance(np.random.default_rng(0).random((64, 3)) * 0.5)
    from . import _bvh

    tree = _bvh.TriangleTree(V[F])
    tree.nearest(np.random.default_rng(0).random((64, 3)) * 5.0, 2.0)
    tree.inside(np.random.default_rng(0).random((64, 3)))
    _fixed.format_rows(np.array([[1.5, -2.25, 3.0, 0.001]]))
    _fixed.column_decimals(np.array([[1.5, -2.25, 3.0]]))
    _fixed.RowText([1, 2, 1, 3], 4).pieces(np.array([[1.5, -2.25, 3.0, 0.001]]))
    from . import _order
    from .io import _records

    for double in (False, True):  # the deviation map's four record layouts
        for more in ([], [("deformation", "<f4")]):
            block = np.empty(2, _records.record_dtype(double, "deviation", "sign_uncertain", more))
            _records.pack_records(np.zeros((2, 3)), np.zeros(2), np.zeros(2, bool), np.zeros((4, 3), np.uint8),
                                  np.zeros(3, np.uint8), -1.0, 1.0, block)

    d = np.random.default_rng(0).normal(size=300_000)
    _order.percentiles(d, [5, 50, 95])
    _order.centred_squares(d, 0.0)
    _order.kth(d, float(d.min()), float(d.max()), 7)
    _order.select(d, float(d.min()), float(d.max()), np.array([0, 1], np.int64))
    _order.histogram_clipped(d, -1.0, 1.0, 8)
    from . import _cluster, _raster, _spacing

    _cluster.radius_groups(np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]]), 1.0)
    _spacing.nearest_other_distances(np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]]), np.array([0, 2]))
    _spacing.k_nearest(np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]]), np.array([0, 2]), 2)

    _raster.splat_indices(np.array([0, 1]), np.array([1, 0]), np.array([0.5, 0.25]), 2, 3, 2)
    from . import _rows

    for P in (np.zeros((3, 3)), np.zeros((3, 4))[:, :3]):  # plain rows, and a view of wider ones
        _rows.move_rows(P, np.eye(3), np.zeros(3))
    kernels = {k: getattr(_nearest, k) for k in ("cell_range", "build", "query", "sign_and_flags", "measure")}
    kernels.update({f"fixed.{k}": getattr(_fixed, k) for k in ("_write_runs", "_pairs", "_max_abs_columns")})
    kernels["records.pack"] = _records.pack
    kernels["raster.nearest_cover"] = _raster.nearest_cover
    kernels["cluster._join"] = _cluster._join
    kernels["spacing.nearest_other"] = _spacing.nearest_other
    kernels["spacing.nearest_k"] = _spacing.nearest_k
    kernels["rows.move"] = _rows._move
    kernels.update({f"bvh.{k}": getattr(_bvh, k) for k in ("build", "query", "inside")})
    kernels.update({f"order.{k}": getattr(_order, k) for k in ("moments", "centred_squares", "select", "kth", "_histogram", "_binned")})
    return {k: int(sum(f.stats.cache_misses.values())) for k, f in kernels.items()}


if __name__ == "__main__":  # python -m registration._numba_cache (scripts/setup.sh)
    import json
    import sys

    sys.stdout.write(json.dumps(warm()) + "\n")
