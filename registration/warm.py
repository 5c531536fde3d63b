"""Every compiled kernel compiled once, with the types real use gives them (``scripts/setup.sh`` runs
``python -m scanqc.registration.warm`` after installing, so no command pays the compile later).

It spans the kernels of several areas (kernels/, io/'s fixed-width writer and record packer, the
deviation's grid), so it lives above them all.
"""

from __future__ import annotations


def warm() -> dict[str, int]:
    """Compile (or load) every kernel with the types real use gives them: a signed distance on a
    small closed mesh, a few rows of the deviations CSV. Returns each kernel's cache misses in this
    process (0: loaded, not compiled)."""
    import numpy as np

    from scanqc.registration.geometry import Mesh
    from scanqc.registration.inspection.deviation import Surface
    from scanqc.registration.io import _fixed
    from scanqc.registration.kernels import nearest as _nearest

    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    Surface(Mesh(V, F, "warm")).signed_distance(np.random.default_rng(0).random((64, 3)) * 0.5)
    from scanqc.registration.kernels import bvh as _bvh

    tree = _bvh.TriangleTree(V[F])
    tree.nearest(np.random.default_rng(0).random((64, 3)) * 5.0, 2.0)
    tree.inside(np.random.default_rng(0).random((64, 3)))
    _fixed.format_rows(np.array([[1.5, -2.25, 3.0, 0.001]]))
    _fixed.column_decimals(np.array([[1.5, -2.25, 3.0]]))
    _fixed.RowText([1, 2, 1, 3], 4).pieces(np.array([[1.5, -2.25, 3.0, 0.001]]))
    from scanqc.registration.io import _records
    from scanqc.registration.kernels import order as _order

    for double in (False, True):  # the deviation map's four record layouts
        for more in ([], [("deformation", "<f4")]):
            block = np.empty(2, _records.record_dtype(double, "deviation", "sign_uncertain", more))
            _records.pack_records(
                np.zeros((2, 3)),
                np.zeros(2),
                np.zeros(2, bool),
                np.zeros((4, 3), np.uint8),
                np.zeros(3, np.uint8),
                -1.0,
                1.0,
                block,
            )

    d = np.random.default_rng(0).normal(size=300_000)
    _order.percentiles(d, [5, 50, 95])
    _order.centred_squares(d, 0.0)
    _order.kth(d, float(d.min()), float(d.max()), 7)
    _order.select(d, float(d.min()), float(d.max()), np.array([0, 1], np.int64))
    _order.histogram_clipped(d, -1.0, 1.0, 8)
    from scanqc.registration.kernels import cluster as _cluster
    from scanqc.registration.kernels import raster as _raster
    from scanqc.registration.kernels import spacing as _spacing

    _cluster.radius_groups(np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]]), 1.0)
    _spacing.nearest_other_distances(np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]]), np.array([0, 2]))
    _spacing.k_nearest(np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]]), np.array([0, 2]), 2)

    _raster.splat_indices(np.array([0, 1]), np.array([1, 0]), np.array([0.5, 0.25]), 2, 3, 2)
    from scanqc.registration.kernels import rows as _rows

    for P in (np.zeros((3, 3)), np.zeros((3, 4))[:, :3]):  # plain rows, and a view of wider ones
        _rows.move_rows(P, np.eye(3), np.zeros(3))
    kernels = {k: getattr(_nearest, k) for k in ("cell_range", "build", "query", "sign_and_flags", "measure")}
    kernels.update({f"fixed.{k}": getattr(_fixed, k) for k in ("_write_runs", "_pairs", "_max_abs_columns")})
    kernels["records.pack"] = _records.pack
    kernels["raster.nearest_cover"] = _raster.nearest_cover
    kernels["cluster._join"] = _cluster._join
    kernels["cluster._cubes"] = _cluster._cubes
    kernels["spacing.nearest_other"] = _spacing.nearest_other
    kernels["spacing.nearest_k"] = _spacing.nearest_k
    kernels["rows.move"] = _rows._move
    kernels.update({f"bvh.{k}": getattr(_bvh, k) for k in ("build", "query", "inside")})
    kernels.update(
        {
            f"order.{k}": getattr(_order, k)
            for k in ("moments", "centred_squares", "select", "kth", "_histogram", "_binned")
        }
    )
    kernels.update(_warm_compare())
    kernels.update(_warm_odometry())
    return {k: int(sum(f.stats.cache_misses.values())) for k, f in kernels.items()}


def _warm_compare() -> dict:
    """The comparison's kernels (hashed grids, grid nearest neighbour, M3C2's cylinders and normals, the
    normals' propagation, the CSV's NaN-aware pass), each on a few points."""
    import numpy as np

    from scanqc.registration.io import _fixed
    from scanqc.registration.kernels import cells as _cells
    from scanqc.registration.kernels import cellsort as _cellsort
    from scanqc.registration.kernels import cylinder as _cyl
    from scanqc.registration.kernels import spacing as _spacing

    P = np.random.default_rng(0).random((64, 3))
    grid = _cells.CellGrid(P, 0.3)
    _cells.CellGrid(P, 1e-3)  # a box of many cells: the hashed path
    eighths = _cells.CellGrid(P, 0.3, octants=True)
    _cells.nearest(grid, _cells.in_grid_order(grid, P[:8] + 0.01)[1])
    _cellsort._sort(np.repeat(P, 1100, axis=0), np.zeros(len(P) * 1100, np.int64), 1, 1)  # (the two-pass sort)
    _spacing.grid_nearest_other_distances(eighths, P, np.arange(4))
    N = np.tile([0.0, 0.0, 1.0], (8, 1))
    _cyl.cylinders(eighths, P[:8], N, 0.2, 0.3, False)
    _cyl.cylinders(eighths, P[:8], N, 0.2, 0.3, True)
    _cyl.normals(eighths, P[:8], [0.2, 0.3])
    _cyl.propagate(P[:8], N.copy(), np.zeros((8, 2), np.int64), np.arange(8))
    _fixed.column_decimals(P, nan=True)
    return {
        "cellsort._sort": _cellsort._sort,
        "cellsort._sort_one_pass": _cellsort._sort_one_pass,
        "cellsort._by_bucket": _cellsort._by_bucket,
        "cells._extent": _cells._extent,
        "spacing._others_in_grid": _spacing._others_in_grid,
        "cells._insert_all": _cells._insert_all,
        "cells._fill": _cells._fill,
        "cells._gather": _cells._gather,
        "cells._numbering": _cells._numbering,
        "cells._numbers_of": _cells._numbers_of,
        "cells._by_slot": _cells._by_slot,
        "cells._by_slot_octants": _cells._by_slot_octants,
        "cells._grow": _cells._grow,
        "cells.nearest_rows": _cells.nearest_rows,
        "cylinder.cylinder_stats": _cyl.cylinder_stats,
        "cylinder.ball_normals": _cyl.ball_normals,
        "cylinder.propagate": _cyl.propagate,
        "fixed._max_abs_finite": _fixed._max_abs_finite,
    }


def _warm_odometry() -> dict:
    """LiDAR odometry's voxel kernels (a frame's thinning, the voxel map's merge and its table) on a few points."""
    import numpy as np

    from scanqc.registration.kernels import voxels as _vox

    P = np.random.default_rng(0).random((64, 3)) * 10.0
    _vox.first_in_voxel(P, 0.5)
    m = _vox.VoxelMap(0.5, 4)
    m.add(P, np.zeros(3), 100.0)
    m.add(P + 0.1, np.zeros(3), 100.0)
    m.grid()
    m.halves()
    return {
        f"voxels.{k}": getattr(_vox, k)
        for k in ("_first_in_voxel", "_merge", "_compact", "_table", "_by_slot", "_halves")
    }


if __name__ == "__main__":  # python -m scanqc.registration.warm (scripts/setup.sh)
    import json
    import sys

    sys.stdout.write(json.dumps(warm()) + "\n")
