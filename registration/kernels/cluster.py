"""Points joined when closer than a radius, and the groups that makes (compiled, numba).

What the worst regions need of SciPy's ``cKDTree.query_pairs`` and ``connected_components``
(importing both cost a one-shot inspection ~0.3 s): points are binned in cubes of the radius, each
point compared with the points of its own and the 26 neighbouring cubes, pairs within the radius
joined by union-find. Groups are numbered by their first point, as SciPy numbers them.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True, inline="always")
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@nb.njit(cache=True, inline="always")
def _find(cells, x, y, z):
    """Row of cube (x, y, z) in the lexicographically sorted (M, 3) ``cells``, or -1."""
    lo, hi = 0, cells.shape[0]
    while lo < hi:
        m = (lo + hi) // 2
        a, b, c = cells[m, 0], cells[m, 1], cells[m, 2]
        if a < x or (a == x and (b < y or (b == y and c < z))):
            lo = m + 1
        else:
            hi = m
    if lo < cells.shape[0] and cells[lo, 0] == x and cells[lo, 1] == y and cells[lo, 2] == z:
        return lo
    return -1


@nb.njit(cache=True)
def _join(P, order, cells, starts, r2):
    """Union-find over the points' pairs within sqrt(r2): ``order`` sorts the points by cube,
    ``cells`` are the sorted distinct cubes, ``starts`` their first rows in ``order`` (and a last end)."""
    n = P.shape[0]
    parent = np.arange(n)
    for c in range(cells.shape[0]):  # each cube's points against its own and its 26 neighbours' (each found once)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    e = _find(cells, cells[c, 0] + dx, cells[c, 1] + dy, cells[c, 2] + dz)
                    if e < c:  # absent, or that pair of cubes was done from the other one
                        continue
                    for a in range(starts[c], starts[c + 1]):
                        i = order[a]
                        for b in range(starts[e], starts[e + 1]):
                            j = order[b]
                            if e == c and j <= i:
                                continue
                            d = (P[i, 0] - P[j, 0]) ** 2 + (P[i, 1] - P[j, 1]) ** 2 + (P[i, 2] - P[j, 2]) ** 2
                            if d <= r2:
                                ri, rj = _root(parent, i), _root(parent, j)
                                if ri != rj:
                                    parent[max(ri, rj)] = min(ri, rj)
    labels = np.empty(n, np.int64)
    count = 0
    for i in range(n):  # a group's root is its first point: numbered in order of first points
        ri = _root(parent, i)
        if ri == i:
            labels[i] = count
            count += 1
        else:
            labels[i] = labels[ri]
    return count, labels


def radius_groups(points: np.ndarray, radius: float) -> tuple[int, np.ndarray]:
    """(number of groups, (N,) group of each point): points within ``radius`` of each other (distance
    at most ``radius``, as ``cKDTree.query_pairs``) are in one group, and so on transitively."""
    P = np.ascontiguousarray(points, dtype=np.float64)
    if len(P) == 0:
        return 0, np.zeros(0, np.int64)
    if not (np.isfinite(radius) and radius > 0) or not np.all(np.isfinite(P)):
        raise ValueError("radius_groups takes finite points and a positive radius")
    cubes = (P - P.min(0)) / radius
    if float(cubes.max()) >= 1e15:
        raise ValueError("the radius is too small for the points' extent")
    q = np.floor(cubes).astype(np.int64)
    order = np.lexsort(q.T[::-1])
    s = q[order]
    first = np.r_[True, np.any(s[1:] != s[:-1], axis=1)]
    starts = np.r_[np.flatnonzero(first), len(P)].astype(np.int64)
    return _join(P, order, np.ascontiguousarray(s[first]), starts, float(radius) ** 2)
