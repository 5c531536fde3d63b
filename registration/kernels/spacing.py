"""Each sampled point's distance to its nearest other point (or its k nearest points), exact, by a sweep
along one axis (compiled, numba).

What :func:`scanqc.registration.cloud.preprocess.measure_spacing` asks of a KD-tree (the second of the two nearest
neighbours of a few thousand of the points) without building one over all of them: the points are
sorted along the axis of their widest spread (1 % to 99 %), and each query walks outward from its own place in
that order, both ways, until the gap along the axis alone exceeds the best distance so far. On a
surface or a line a walk meets a thin slab of the cloud (300,000 points of a 10 M-point scan, 4,000
queries: 0.03 s where building the tree took 0.1 s). The distances are the KD-tree's, value for value:
the same squared sums in the same order, one square root.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped, launch
from scanqc.registration.kernels.cells import _nearest_one
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True, inline="always")
def _d2(P, i, j):
    return (P[i, 0] - P[j, 0]) ** 2 + (P[i, 1] - P[j, 1]) ** 2 + (P[i, 2] - P[j, 2]) ** 2


@nb.njit(cache=True)
def _walk(S, i, axis):
    """Squared distance from ``S[i]`` to its nearest other point, walking outward from row i both ways until
    the gap along ``axis`` alone exceeds the best so far."""
    n = S.shape[0]
    x = S[i, axis]
    best = np.inf
    up, down = i + 1, i - 1
    go_up, go_down = up < n, down >= 0
    while go_up or go_down:
        if go_up:
            g = S[up, axis] - x
            if g * g > best:
                go_up = False
            else:
                best = min(best, _d2(S, i, up))
                up += 1
                go_up = up < n
        if go_down:
            g = x - S[down, axis]
            if g * g > best:
                go_down = False
            else:
                best = min(best, _d2(S, i, down))
                down -= 1
                go_down = down >= 0
    return best


@nb.njit(parallel=True, cache=True, nogil=True)
def nearest_other(S, at, axis, nchunks):
    """Squared distance from each point ``S[at[k]]`` to its nearest other point of ``S``, the points
    sorted along ``axis`` (and so walked in memory order); the queries split over the threads."""
    m = at.shape[0]
    out = np.empty(m)
    step = (m + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        for k in range(ch * step, min(m, (ch + 1) * step)):
            out[k] = _walk(S, at[k], axis)
    return out


@nb.njit(cache=True)
def nearest_k(S, at, axis, k):
    """The ``k`` nearest points of ``S`` (itself among them) to each ``S[at[j]]``, the points sorted along
    ``axis``: (rows of S, squared distances), nearest first; a walk stops where the gap along the axis
    alone exceeds the k-th best so far (ties: the lower row first, as a stable sort of the distances)."""
    n = S.shape[0]
    rows = np.empty((at.shape[0], k), np.int64)
    dist = np.empty((at.shape[0], k))
    for j in range(at.shape[0]):
        i = at[j]
        x = S[i, axis]
        br = rows[j]
        bd = dist[j]
        br[0], bd[0] = i, 0.0
        m = 1
        up, down = i + 1, i - 1
        while up < n or down >= 0:
            worst = bd[m - 1] if m == k else np.inf
            cand = -1
            if up < n and (S[up, axis] - x) ** 2 <= worst:
                cand = up
                up += 1
            elif down >= 0 and (x - S[down, axis]) ** 2 <= worst:
                cand = down
                down -= 1
            else:
                if up < n and (S[up, axis] - x) ** 2 > worst:
                    up = n
                if down >= 0 and (x - S[down, axis]) ** 2 > worst:
                    down = -1
                continue
            d = _d2(S, i, cand)
            if m < k or d < bd[m - 1] or (d == bd[m - 1] and cand < br[m - 1]):
                t = m if m < k else k - 1  # insert, keeping (distance, row) ascending
                while t > 0 and (bd[t - 1] > d or (bd[t - 1] == d and br[t - 1] > cand)):
                    if t < k:
                        bd[t], br[t] = bd[t - 1], br[t - 1]
                    t -= 1
                bd[t], br[t] = d, cand
                m = min(m + 1, k)
    return rows, dist


def sweep_axis(P: np.ndarray) -> int:
    """The axis of the widest robust spread (a few strays must not pick the thin axis of a flat scan)."""
    s = np.sort(P[:: len(P) // 4_000 + 1], axis=0)
    n = len(s) - 1  # (the 1 % to 99 % spread, and a hair of the whole one to break its ties)
    return int(np.argmax(s[round(0.99 * n)] - s[round(0.01 * n)] + 1e-12 * (s[-1] - s[0])))


def k_nearest(P: np.ndarray, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(distances, indices into ``P``), each (len(queries), k), nearest first, of the ``k`` nearest points of
    ``P`` to each of the points ``P[queries]`` (the point itself first): (N, 3) finite float64 points, N >= k."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    if len(P) < k or k < 1 or not np.all(np.isfinite(P)):
        raise ValueError("k_nearest takes at least k >= 1 finite points")
    axis = sweep_axis(P)
    order = np.argsort(P[:, axis], kind="stable")
    rank = np.empty(len(P), dtype=np.int64)
    rank[order] = np.arange(len(P))
    rows, d2 = nearest_k(P[order], rank[np.asarray(queries, dtype=np.int64)], axis, int(k))
    return np.sqrt(d2), order[rows]


def nearest_other_distances(P: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Distance from each of the points ``P[queries]`` to its nearest other point of ``P`` (0 for a
    duplicate): (N, 3) finite float64 points, at least two."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    if len(P) < 2 or not np.all(np.isfinite(P)):
        raise ValueError("nearest_other_distances takes two or more finite points")
    axis = sweep_axis(P)
    order = np.argsort(P[:, axis])
    rank = np.empty(len(P), dtype=np.int64)
    rank[order] = np.arange(len(P))
    at = rank[np.asarray(queries, dtype=np.int64)]
    with launch(100 * len(at)):  # (the work: a query walks a hundred points or more)
        return np.sqrt(nearest_other(P[order], at, axis, nb.get_num_threads()))


@nb.njit(cache=True, nogil=True)
def _others_in_grid(P, at, S, order, lo, h, dims, keys, first, count, mask, rings):
    """Squared distance from each ``P[at[k]]`` to its nearest other point, in a grid of P (sorted points S, their
    rows ``order``): the grid's ring search (:func:`.cells._nearest_one`) passing over the point's own row; inf
    when none is within ``rings`` rings."""
    out = np.empty(at.shape[0])
    for k in range(at.shape[0]):
        i = at[k]
        q = P[i]
        out[k] = _nearest_one(q[0], q[1], q[2], S, lo, h, dims, keys, first, count, mask, rings, np.inf, order, i)[0]
    return out


def searchable(grid, n: int) -> bool:
    """Whether a grid of n points has cells fine enough to search for a nearest point (under 4,096 a cell)."""
    return n <= 4096 * np.count_nonzero(grid.keys >= 0)


def grid_nearest_other_distances(grid, P: np.ndarray, queries: np.ndarray, rings: int = 2) -> np.ndarray:
    """As :func:`nearest_other_distances`, searching a :class:`.cells.CellGrid` built over ``P`` (M3C2's, whose
    cells hold tens to hundreds of points): no sort of the cloud. A query with no other point within
    ``rings`` cells falls back to the sweep, as do all where the cells hold thousands of points each."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    at = np.asarray(queries, dtype=np.int64)
    if len(grid.order) != len(P):
        raise ValueError("the grid is not over these points")
    if not searchable(grid, len(P)):
        return nearest_other_distances(P, at)
    pts, lo, h, dims, keys, first, count, mask = grid.args()
    d2 = _others_in_grid(P, at, pts, grid.order, lo, h, dims, keys, first, count, mask, int(rings))
    out = np.sqrt(d2)
    far = ~np.isfinite(d2)
    if far.any():
        out[far] = nearest_other_distances(P, at[far])
    return out
