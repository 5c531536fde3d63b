"""Preprocessing: finite filtering, scale measurement, voxel downsampling, outlier removal,
normal estimation with consistent orientation, and the automatic voxel size.

Every length here derives from one scale, the voxel size (see :mod:`scanqc.registration.config`).
"""

from __future__ import annotations

import logging
import sys

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.neighbors import Tree, bounds, nearest
from scanqc.registration.errors import InputError, ParameterError
from scanqc.registration.units import extent

log = logging.getLogger(__name__)


def finite(points: NDArray) -> NDArray[np.float64]:
    """Rows of ``points`` that are finite; raises when none are."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {P.shape}")
    ok = np.all(np.isfinite(P), axis=1)
    if not ok.any():
        raise InputError("no finite points")
    return P if ok.all() else P[ok]


def sorted_unique(a: NDArray) -> NDArray:
    """``np.unique(a)`` of a 1-D array by one sort (numpy 2's hashed unique took 75-115 ms on 300,000
    integers, the sort 3 ms; the same values)."""
    s = np.sort(np.asarray(a).ravel())
    return s[np.r_[True, s[1:] != s[:-1]]] if len(s) else s


def random_subset(n: int, k: int, seed: int = 0) -> NDArray[np.int64]:
    """``min(k, n)`` distinct indices of ``n``, seeded, in scan order: one at random in each of k runs
    of consecutive indices, the runs ``n // k`` or one more wide (an index's chance is one over its
    run's width: equal to within 1 / (n // k); the whole scan covered). O(k): ~10-35 ms for 400,000 of
    ten million, where a random number for every point, a permutation or a hashed draw with repeats
    cost 0.1-0.7 s."""
    if n <= k:
        return np.arange(n)
    edges = (np.arange(k + 1, dtype=np.int64) * n) // k  # integer runs, each at least one index wide
    width = np.diff(edges)
    return edges[:-1] + (np.random.default_rng(seed).random(k) * width).astype(np.int64)


def measure_spacing(points: NDArray, *, sample: int = 4000, seed: int = 0, max_tree: int = 300_000, grid=None) -> float:
    """Median nearest-neighbour distance (the scan's point spacing), from a random subset.

    Beyond ``max_tree`` points the KD-tree is built on a uniform random subset of m points and the
    result scaled by sqrt(m / N): on a surface the spacing goes as one over the square root of the
    density, so the full cloud need not be indexed just to measure it. ``grid``: a
    :class:`..kernels.cells.CellGrid` over exactly these points (M3C2's search grid), which answers the
    queries exactly over every point (no subset, no sort) where its cells hold under a few thousand points."""
    P = np.asarray(points)
    if len(P) < 2:
        raise InputError("need at least 2 points to measure spacing")
    rng = np.random.default_rng(seed)
    scale = 1.0
    if grid is not None:
        from scanqc.registration.kernels.spacing import grid_nearest_other_distances, searchable

        if searchable(grid, len(P)):
            idx = rng.choice(len(P), size=min(sample, len(P)), replace=False)
            return _median_gap(grid_nearest_other_distances(grid, P, idx), scale)
    if len(P) > max_tree:  # distinct uniform indices (a draw with repeats, deduplicated: no permutation of all N)
        P = P[sorted_unique(rng.integers(0, len(P), size=max_tree))]
        scale = np.sqrt(len(P) / len(points))
    idx = rng.choice(len(P), size=min(sample, len(P)), replace=False)
    if "scanqc.registration.kernels.jit" in sys.modules and np.isfinite(P).all():
        # the compiled kernels run in this process already (an inspection): the same distances by a sweep,
        # without a KD-tree over every point (scanqc.registration.kernels.spacing: 0.03-0.04 s where the tree took 0.1
        # s)
        from scanqc.registration.kernels.spacing import nearest_other_distances

        nn = nearest_other_distances(P, idx)
    else:
        nn = nearest(Tree(P), P[idx], k=2)[0][:, 1]
    return _median_gap(nn, scale)


def _median_gap(nn: NDArray, scale: float) -> float:
    nn = nn[nn > 0]
    if len(nn) == 0:
        raise InputError("all points coincide: the cloud has no extent")
    return float(np.median(nn) * scale)


def isolated_points(points: NDArray, radius: float, *, few: int = 4) -> NDArray[np.bool_]:
    """Points with fewer than ``few`` others in their cell and the 26 cells around it, on a grid of
    ``radius``: stray returns scattered in the air around a scanned part. A surface sampled at a spacing
    s has about (3 radius / s)^2 points in such a block (144 at radius = 4 s; a quarter of that at an edge
    or a corner), a scatter of strays a few. Only the points in cells holding fewer than ``few`` + 1 are
    looked up (a sort, then 26 searches on those)."""
    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0 or not radius > 0:
        return np.zeros(len(P), bool)
    lo, hi = bounds(P)
    span_f = np.floor((hi - lo) / radius) + 3  # as floats first: a huge extent for the radius wraps an int64
    if not np.all(np.isfinite(span_f)) or float(np.prod(span_f)) >= 2.0**62:
        return np.zeros(len(P), bool)  # a grid beyond int64: nothing called isolated
    span = span_f.astype(np.int64)
    k = np.floor((P - lo) / radius).astype(np.int64) + 1
    flat = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
    cells, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    cand = np.flatnonzero(counts <= few)  # cells that may be a stray's
    around = counts[cand] - 1
    for dx, dy, dz in ((a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)):
        q = cells[cand] + (dx * span[1] + dy) * span[2] + dz
        j = np.minimum(np.searchsorted(cells, q), len(cells) - 1)
        around += np.where(cells[j] == q, counts[j], 0)
    lonely = np.zeros(len(cells), bool)
    lonely[cand[around < few]] = True
    return lonely[inv.reshape(-1)]


def roughness(points: NDArray, *, sample: int = 1500, k: int = 12, seed: int = 0, max_points: int = 30_000) -> float:
    """The scan's own noise, independent of any pose: the median, over ``sample`` random points, of the
    RMS distance of each one's ``k`` nearest neighbours from their least-squares plane (corrected for the
    plane's three fitted parameters), among at most ``max_points`` of the points (a random subset: a
    KD-tree of 300,000 took 0.6 s, of 30,000 0.015 s). Curvature adds to it a little (the neighbourhood's
    sagitta, larger on a subset), so it is an upper bound of the noise on curved parts and the noise itself
    on flat ones."""
    P = np.asarray(points, dtype=np.float64)
    if len(P) <= k:
        return float("nan")
    rng = np.random.default_rng(seed)
    if len(P) > max_points:
        P = P[rng.choice(len(P), size=max_points, replace=False)]
    idx = rng.choice(len(P), size=min(sample, len(P)), replace=False)
    from scanqc.registration.kernels.spacing import (
        k_nearest,
    )  # (the KD-tree's neighbours by a sweep: no tree, no Open3D to import)

    _, nn = k_nearest(P, idx, k)
    Q = P[nn] - P[nn].mean(axis=1, keepdims=True)
    lam = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", Q, Q) / k)[:, 0]
    return float(np.sqrt(np.median(np.maximum(lam, 0.0)) * k / (k - 3)))


def guess_units(points: NDArray) -> dict:
    """Likely length unit from the extent: a hint to report, never applied silently."""
    diag = float(np.linalg.norm(extent(points)))
    if diag < 0.005:
        unit, note = "unknown", "extent under 5 mm even in metres: check the units"
    elif diag < 3.0:
        unit, note = "m", "object-sized in metres (or a very small part in inches)"
    elif diag < 40.0:
        unit, note = "inch", "could be inches (a part) or metres (a room)"
    elif diag < 3000.0:
        unit, note = "mm", "part-sized in millimetres (or a scene in metres)"
    else:
        unit, note = "mm", "large extent: a scene in metres or a large part in millimetres"
    return {"likely": unit, "diagonal": diag, "note": note}


def local_origin(points: NDArray) -> NDArray[np.float64]:
    """A rounded centre used to shift far-from-origin coordinates (e.g. survey grids) near zero."""
    c = np.median(np.asarray(points)[:: max(1, len(points) // 10000)], axis=0)
    return np.asarray(c, dtype=np.float64)


def voxel_downsample(points: NDArray, voxel: float, normals: NDArray | None = None):
    """Centroid (and mean normal, renormalised) per occupied voxel, on Open3D's grid (cells from the points'
    lower bound less half a voxel): the same points as its ``voxel_down_sample``, in the order of their cells.
    Returns (points, normals or None)."""
    P, (N,) = _voxel_means(points, voxel, normals)
    if N is not None:
        N = N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)
    return P, N


def _voxel_means(points: NDArray, voxel: float, *extra: NDArray | None) -> tuple[NDArray, tuple]:
    """(centroids, (means of each of ``extra``, None where None)) of the points in each occupied voxel."""
    if not voxel > 0:
        raise ParameterError(f"voxel size must be > 0, got {voxel}")
    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0:
        return np.zeros((0, 3)), tuple(None if e is None else np.zeros((0, 3)) for e in extra)
    low, high = bounds(P)
    lo = low - 0.5 * voxel
    span = (high + 0.5 * voxel - lo) / voxel
    if not np.all(np.isfinite(span)) or float(span.max()) > 2**31 - 1:  # Open3D's "voxel_size is too small"
        ext = float(np.linalg.norm(np.ptp(P, axis=0)))
        raise InputError(
            f"the cloud spans {ext:.3g} with a voxel of {voxel:.3g}: too large a ratio (a corrupt file or wrong units?)"
        )
    cells = np.floor((P - lo) / voxel).astype(np.int64)
    dims = np.floor((high - lo) / voxel).astype(np.int64) + 1  # (the highest cell: the map is monotonic)
    if float(dims[0]) * float(dims[1]) * float(dims[2]) < 2.0**62:
        key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        order = np.argsort(key, kind="stable")
        k = key[order]
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    else:  # a grid past int64: by rows
        order = np.lexsort(cells.T[::-1])
        c = cells[order]
        starts = np.flatnonzero(np.r_[True, np.any(c[1:] != c[:-1], axis=1)])
    counts = np.diff(np.r_[starts, len(P)]).astype(np.float64)[:, None]

    def mean(X):
        return np.add.reduceat(np.asarray(X, dtype=np.float64)[order], starts, axis=0) / counts

    return mean(P), tuple(None if e is None else mean(e) for e in extra)


def remove_outliers(
    points: NDArray, *, neighbors: int = 20, std_ratio: float = 2.5, radius: float | None = None, min_neighbors: int = 4
) -> NDArray[np.int64]:
    """Indices of the points kept by the outlier filters: Open3D's radius and statistical filters, the same
    rules on our KD-tree (scanqc.registration.cloud.neighbors.Tree), the same points kept.

    With ``radius`` (on a voxel grid: 2 voxels), a point stays when more than ``min_neighbors + 1``
    points (itself included) lie strictly within it: on a surface every grid point has several, an isolated
    stray return has none. Then the statistical filter drops points whose mean distance to their
    ``neighbors`` nearest (itself included) is not below the mean of those means plus ``std_ratio``
    standard deviations, and points whose mean is zero (duplicates).
    """
    P = np.asarray(points, dtype=np.float64)
    keep = np.arange(len(P))
    if radius is not None and len(P) > min_neighbors:
        keep = keep[_radius_kept(P, min_neighbors + 1, float(radius))]
    if len(keep) > neighbors:
        keep = keep[_statistical_kept(P[keep], neighbors, std_ratio)]
    return keep


def _radius_kept(P: NDArray, nb_points: int, radius: float) -> NDArray[np.int64]:
    """Open3D's ``remove_radius_outlier(nb_points, radius)``: kept when more than ``nb_points`` points
    (itself included) lie strictly within ``radius``."""
    k = nb_points + 1
    if k > len(P):
        return np.zeros(0, dtype=np.int64)
    d2, _ = Tree(P).squared(P, k)
    return np.flatnonzero(d2[:, k - 1] < radius * radius)


def _statistical_kept(P: NDArray, neighbors: int, std_ratio: float) -> NDArray[np.int64]:
    """Open3D's ``remove_statistical_outlier(neighbors, std_ratio)``: the mean distance to the ``neighbors``
    nearest points (itself included); kept when positive and under mean + ``std_ratio`` x the sample
    standard deviation of the positive means."""
    d2, _ = Tree(P).squared(P, min(neighbors, len(P)))
    avg = np.sqrt(d2).mean(axis=1)
    pos = avg > 0
    mean = avg[pos].sum() / len(avg)
    std = np.sqrt(((avg[pos] - mean) ** 2).sum() / (len(avg) - 1)) if len(avg) > 1 else 0.0
    return np.flatnonzero(pos & (avg < mean + std_ratio * std))


def occupied_voxels(points: NDArray, voxel: float) -> int:
    """Number of occupied voxels, not counting isolated outliers: where the voxel of a typical
    point (the point-weighted median occupancy) holds 6 or more points, voxels holding a single
    point are left out."""
    lo, hi = bounds(points)
    span_f = np.floor((hi - lo) / voxel) + 1
    if np.all(np.isfinite(span_f)) and float(np.prod(span_f)) < 2.0**62:
        keys = np.floor((points - lo) / voxel).astype(np.int64)
        span = span_f.astype(np.int64)
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, counts = np.unique(flat, return_counts=True)
    else:  # a grid past int64 (voxels far finer than the extent): voxel rows, or each distinct point its own
        rows = np.floor((points - lo) / voxel)
        _, counts = np.unique(rows if np.all(np.isfinite(rows)) else points, axis=0, return_counts=True)
    c = np.sort(counts)
    typical = c[np.searchsorted(np.cumsum(c), 0.5 * c.sum())]
    if typical >= 6:
        return int((counts >= 2).sum())
    return len(counts)


def auto_voxel(points: NDArray, *, target_points: int = 2500, spacing: float | None = None) -> float:
    """Voxel size for the global stage: the one whose grid keeps about ``target_points`` points.

    Starts from the measured spacing (a surface of n points at spacing s covers about n s^2, so a
    voxel v keeps about n (s/v)^2), then corrects by counting occupied voxels, so that density
    variations (near and far returns of a LiDAR) do not fool it, nor do isolated outliers (see
    occupied_voxels). Never finer than 2x the spacing.
    """
    P = np.asarray(points)
    s = spacing if spacing is not None else measure_spacing(P)
    if len(P) <= target_points:
        return 2.0 * s
    v = max(2.0 * s, s * np.sqrt(len(P) / target_points))
    # counting occupied voxels of about target_points cells needs far fewer than millions of points
    C = (
        P
        if len(P) <= 100 * target_points
        else P[np.random.default_rng(0).choice(len(P), 100 * target_points, replace=False)]
    )
    for _ in range(8):
        n = max(occupied_voxels(C, v), 1)
        ratio = n / target_points
        if 0.8 < ratio < 1.25:
            break
        v *= ratio**0.5
    return float(max(v, 2.0 * s))


def _downsample_colored(points: NDArray, colors: NDArray, voxel: float) -> tuple[NDArray, NDArray]:
    """Centroid and mean colour per occupied voxel (the same grid as voxel_downsample)."""
    P, (C,) = _voxel_means(points, voxel, colors)
    return P, np.clip(C, 0.0, 1.0)


def make_level(
    points: NDArray,
    voxel: float,
    *,
    normal_radius_factor: float | None,
    spacing: float,
    denoise: bool = False,
    colors: NDArray | None = None,
) -> CloudLevel:
    """Downsample ``points`` (and their ``colors``, averaged) to ``voxel`` (kept as is when the voxel
    is under the spacing); ``denoise`` also drops statistical outliers. Normals use a ball of
    ``normal_radius_factor`` voxels, or the 20 nearest neighbours when it is None."""
    C = colors
    if voxel <= spacing:
        P = points
    elif colors is None:
        P = voxel_downsample(points, voxel)[0]
    else:
        P, C = _downsample_colored(points, colors, voxel)
    if denoise and len(P) > 100:
        kept = remove_outliers(P, radius=2.0 * max(voxel, spacing))
        if len(kept) >= 0.3 * len(P):  # never let the filter eat the cloud
            P = P[kept]
            C = None if C is None else C[kept]
    if len(P) < 10:
        raise InputError(f"only {len(P)} points left at voxel {voxel:.4g}: the cloud is too small or too sparse")
    radius = None if normal_radius_factor is None else normal_radius_factor * max(voxel, spacing)
    return CloudLevel(voxel, P, radius, colors=C)
