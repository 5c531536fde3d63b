"""Points joined when closer than a radius, and the groups that makes (compiled, numba).

What the worst regions need of SciPy's ``cKDTree.query_pairs`` and ``connected_components``
(importing both cost a one-shot inspection ~0.3 s): points are binned in cubes of the radius, each
point compared with the points of its own and the 26 neighbouring cubes, pairs within the radius
joined by union-find. The cubes are sorted, so a cube's neighbours are found by nine pointers that only
move forward (a binary search per neighbour took 3.6 ms at 5,000 points). Groups are numbered by their
first point, as SciPy numbers them.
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
def _before(cells, p, x, y, z):
    """Whether cube ``cells[p]`` comes before (x, y, z) in lexicographic order."""
    a, b, c = cells[p, 0], cells[p, 1], cells[p, 2]
    return a < x or (a == x and (b < y or (b == y and c < z)))


@nb.njit(cache=True, inline="always")
def _pairs(P, order, starts, c, e, r2, parent):
    """Union of the points of cubes c and e (e >= c; within c, each pair once) closer than sqrt(r2)."""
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


@nb.njit(cache=True)
def _join(P, order, cells, starts, r2):
    """Union-find over the points' pairs within sqrt(r2): ``order`` sorts the points by cube,
    ``cells`` are the sorted distinct cubes, ``starts`` their first rows in ``order`` (and a last end)."""
    n, m = P.shape[0], cells.shape[0]
    parent = np.arange(n)
    at = np.zeros(9, np.int64)  # per (dx, dy): the first cube at or after (x + dx, y + dy, z - 1)
    for c in range(m):  # each cube's points against its own and its 26 neighbours' (each pair of cubes once)
        x, y, z = cells[c, 0], cells[c, 1], cells[c, 2]
        for k in range(9):
            tx, ty = x + k // 3 - 1, y + k % 3 - 1
            p = at[k]  # the cubes ascend, and so does each offset target: the pointers only move forward
            while p < m and _before(cells, p, tx, ty, z - 1):
                p += 1
            at[k] = p
            while p < m and cells[p, 0] == tx and cells[p, 1] == ty and cells[p, 2] <= z + 1:
                if p >= c:  # a cube before c was paired with c from that cube's side
                    _pairs(P, order, starts, c, p, r2, parent)
                p += 1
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
    order, cells, starts = _cubes(P, float(radius))
    if len(starts) == 0:  # (over 2**21 cubes along an axis: the three indices sorted as columns)
        q = (P - P.min(0)) / radius
        if float(q.max()) >= 1e15:
            raise ValueError("the radius is too small for the points' extent")
        q = np.floor(q).astype(np.int64)
        order = np.lexsort(q.T[::-1])
        s = q[order]
        first = np.r_[True, np.any(s[1:] != s[:-1], axis=1)]
        cells, starts = np.ascontiguousarray(s[first]), np.r_[np.flatnonzero(first), len(P)].astype(np.int64)
    return _join(P, order, cells, starts, float(radius) ** 2)


@nb.njit(cache=True)
def _cubes(P, radius):
    """(the points' order by cube, the distinct cubes in (x, y, z) order, their first rows in that order and a
    last end): each cube's three indices packed in one key (21 bits each) and the keys sorted once (a lexsort
    of the three columns and numpy's steps around it took 1.1 ms at 5,333 points); no starts where an axis
    spans 2**21 cubes or more."""
    n = P.shape[0]
    lo = np.empty(3)
    for a in range(3):
        lo[a] = P[:, a].min()
    key = np.empty(n, np.int64)
    for i in range(n):
        u = (P[i, 0] - lo[0]) / radius, (P[i, 1] - lo[1]) / radius, (P[i, 2] - lo[2]) / radius
        if max(u[0], u[1], u[2]) >= 1 << 21:
            return key, np.empty((0, 3), np.int64), np.empty(0, np.int64)
        key[i] = (int(np.floor(u[0])) << 42) | (int(np.floor(u[1])) << 21) | int(np.floor(u[2]))
    order = np.argsort(key, kind="mergesort")
    m = 0
    for k in range(n):
        if k == 0 or key[order[k]] != key[order[k - 1]]:
            m += 1
    cells = np.empty((m, 3), np.int64)
    starts = np.empty(m + 1, np.int64)
    m = 0
    mask = (1 << 21) - 1
    for k in range(n):
        v = key[order[k]]
        if k == 0 or v != key[order[k - 1]]:
            cells[m, 0], cells[m, 1], cells[m, 2] = v >> 42, (v >> 21) & mask, v & mask
            starts[m] = k
            m += 1
    starts[m] = n
    return order, cells, starts
