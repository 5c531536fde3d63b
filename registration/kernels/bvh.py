"""Compiled (numba) exact closest points on a triangle mesh, anywhere: a bounding-volume hierarchy.

The grid of :mod:`scanqc.registration.kernels.nearest` answers points within its radius of the surface; this
answers the rest (a scan point off the part, a pose still far from the fit), in float64 like the
grid (Ericson's closest point on a triangle, :func:`scanqc.registration.kernels.nearest.closest`), where Open3D's
BVH (``RaycastingScene.compute_closest_points``) worked in float32; about as fast as it on points with no
bound, faster where ``within`` prunes (docs/benchmarks.md).

Build: nodes split at the middle of their centroids' longest extent (at the median when that leaves
a side empty), leaves of at most ``LEAF`` triangles; boxes in float64. Query: depth first, the
nearer child first, a node skipped when its box is no nearer than the best so far; each point starts
from the previous point's triangle (scans and fits come in order). ``within``: nothing farther than
that is looked for (face -1 then), so a fit that drops pairs beyond its gate never pays for them.

Inside or outside (:meth:`TriangleTree.inside`, a closed mesh's ray parity): the triangles each of three rays
from the point crosses (Moller-Trumbore in float64), counted through the same hierarchy; a point is inside
where at least two of the three counts are odd (a ray through an edge or a vertex miscounts; three fixed
directions, skew to every axis, rarely all do). Open3D's ``compute_occupancy`` did this in float32.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.jit import nb
from scanqc.registration.kernels.nearest import closest

find_shipped(__file__)

LEAF = 4
MIDPOINT_LEVELS = 48  # below this depth every node splits at its median: depth <= 48 + log2(n) whatever the mesh
STACK = 128  # the query's stack (each level keeps at most one sibling there): > 48 + log2(2^63)


@nb.njit(cache=True)
def _split(order, C, s, e, median):
    """Partition order[s:e] about the middle of its centroids' longest extent; returns the split index
    (at the median with ``median``, or when the middle would leave one side empty)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for t in range(s, e):
        f = order[t]
        for k in range(3):
            lo[k] = min(lo[k], C[f, k])
            hi[k] = max(hi[k], C[f, k])
    ax = 0
    for k in range(1, 3):
        if hi[k] - lo[k] > hi[ax] - lo[ax]:
            ax = k
    mid = 0.5 * (lo[ax] + hi[ax])
    i, j = s, e - 1
    while i <= j and not median:
        if C[order[i], ax] < mid:
            i += 1
        else:
            order[i], order[j] = order[j], order[i]
            j -= 1
    if median or i == s or i == e:  # every centroid on one side (equal centroids): the median of the order
        keys = np.empty(e - s)
        for t in range(s, e):
            keys[t - s] = C[order[t], ax]
        sub = order[s:e][np.argsort(keys, kind="mergesort")]
        order[s:e] = sub
        i = s + (e - s) // 2
    return i


@nb.njit(cache=True)
def build(T):
    """(order, box_lo, box_hi, child, start, count) of the hierarchy over triangles T (n, 3, 3):
    node 0 the root; an inner node's children are child[i] and child[i] + 1; a leaf (count > 0) holds
    order[start:start + count]."""
    n = T.shape[0]
    C = np.empty((n, 3))
    for f in range(n):
        for k in range(3):
            C[f, k] = (T[f, 0, k] + T[f, 1, k] + T[f, 2, k]) / 3.0
    order = np.arange(n).astype(np.int32)
    m = max(1, 2 * n)
    box_lo, box_hi = np.empty((m, 3)), np.empty((m, 3))
    child, start, count = np.zeros(m, np.int32), np.zeros(m, np.int32), np.zeros(m, np.int32)
    todo = np.empty((m, 3), np.int64)  # (node, first, end) still to build
    todo[0, 0], todo[0, 1], todo[0, 2] = 0, 0, n
    top, nodes, depth = 1, 1, np.zeros(m, np.int32)
    while top:
        top -= 1
        node, s, e = todo[top, 0], todo[top, 1], todo[top, 2]
        for k in range(3):
            box_lo[node, k], box_hi[node, k] = np.inf, -np.inf
        for t in range(s, e):
            f = order[t]
            for v in range(3):
                for k in range(3):
                    box_lo[node, k] = min(box_lo[node, k], T[f, v, k])
                    box_hi[node, k] = max(box_hi[node, k], T[f, v, k])
        if e - s <= LEAF:
            start[node], count[node] = s, e - s
            continue
        i = _split(order, C, s, e, depth[node] >= MIDPOINT_LEVELS)
        a = nodes
        nodes += 2
        child[node] = a
        depth[a], depth[a + 1] = depth[node] + 1, depth[node] + 1
        todo[top, 0], todo[top, 1], todo[top, 2] = a, s, i
        todo[top + 1, 0], todo[top + 1, 1], todo[top + 1, 2] = a + 1, i, e
        top += 2
    return (
        order,
        box_lo[:nodes].copy(),
        box_hi[:nodes].copy(),
        child[:nodes].copy(),
        start[:nodes].copy(),
        count[:nodes].copy(),
    )


@nb.njit(cache=True, inline="always")
def _box_d2(px, py, pz, lo, hi, node):
    dx = lo[node, 0] - px if px < lo[node, 0] else (px - hi[node, 0] if px > hi[node, 0] else 0.0)
    dy = lo[node, 1] - py if py < lo[node, 1] else (py - hi[node, 1] if py > hi[node, 1] else 0.0)
    dz = lo[node, 2] - pz if pz < lo[node, 2] else (pz - hi[node, 2] if pz > hi[node, 2] else 0.0)
    return dx * dx + dy * dy + dz * dz


@nb.njit(cache=True, inline="always")
def _try(px, py, pz, T, f):
    """The closest point of triangle f and its squared distance."""
    x, y, z, w0, w1, w2 = closest(
        px,
        py,
        pz,
        T[f, 0, 0],
        T[f, 0, 1],
        T[f, 0, 2],
        T[f, 1, 0],
        T[f, 1, 1],
        T[f, 1, 2],
        T[f, 2, 0],
        T[f, 2, 1],
        T[f, 2, 2],
    )
    return (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2, x, y, z, w0, w1, w2


@nb.njit(cache=True)
def _one(px, py, pz, T, order, lo, hi, child, start, count, limit2, prev, stack, out, i):
    """Point i's nearest triangle (within sqrt(limit2)) into out rows i; returns its face or -1."""
    best, bf = limit2, -1
    if prev >= 0:
        d2, x, y, z, w0, w1, w2 = _try(px, py, pz, T, prev)
        if d2 < best:
            best, bf = d2, prev
            out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = x, y, z, w0, w1, w2
    top = 0
    if _box_d2(px, py, pz, lo, hi, 0) < best:
        stack[0] = 0
        top = 1
    while top:
        top -= 1
        node = stack[top]
        if _box_d2(px, py, pz, lo, hi, node) >= best:
            continue
        if count[node] > 0:
            for t in range(start[node], start[node] + count[node]):
                f = order[t]
                if f == prev:
                    continue
                d2, x, y, z, w0, w1, w2 = _try(px, py, pz, T, f)
                if d2 < best:
                    best, bf = d2, f
                    out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = x, y, z, w0, w1, w2
            continue
        a = child[node]
        da, db = _box_d2(px, py, pz, lo, hi, a), _box_d2(px, py, pz, lo, hi, a + 1)
        if da <= db:  # the nearer child on top: popped first
            if db < best:
                stack[top] = a + 1
                top += 1
            if da < best:
                stack[top] = a
                top += 1
        else:
            if da < best:
                stack[top] = a
                top += 1
            if db < best:
                stack[top] = a + 1
                top += 1
    return bf


@nb.njit(parallel=True, cache=True)
def query(P, T, order, lo, hi, child, start, count, limit2, nchunks):
    """(face or -1, closest points, barycentric weights) of points P (n, 3) within sqrt(limit2)."""
    n = P.shape[0]
    face = np.full(n, -1, np.int64)
    out = np.zeros((n, 6))
    step = (n + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        stack = np.empty(STACK, np.int32)
        prev = -1
        for i in range(ch * step, min(n, (ch + 1) * step)):
            bf = _one(P[i, 0], P[i, 1], P[i, 2], T, order, lo, hi, child, start, count, limit2, prev, stack, out, i)
            face[i] = bf
            if bf >= 0:
                prev = bf
    return face, np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])


RAYS = np.array([[0.5465, 0.6176, 0.5656], [-0.7282, 0.3943, 0.5606], [0.2461, -0.8597, 0.4476]])
RAYS /= np.linalg.norm(RAYS, axis=1, keepdims=True)  # the parity test's directions: skew to the axes and each other


@nb.njit(cache=True, inline="always")
def _ray_meets(o, inv, lo, hi, node):
    """Whether the ray o + t d, t >= 0 (inv = 1 / d, every component finite) meets the node's box."""
    t0, t1 = 0.0, np.inf
    for k in range(3):
        a, b = (lo[node, k] - o[k]) * inv[k], (hi[node, k] - o[k]) * inv[k]
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
    return t0 <= t1


@nb.njit(cache=True, inline="always")
def _crosses(o, d, T, f):
    """Whether the ray o + t d, t > 0 crosses triangle f (Moller-Trumbore; a ray in its plane does not)."""
    e1x, e1y, e1z = T[f, 1, 0] - T[f, 0, 0], T[f, 1, 1] - T[f, 0, 1], T[f, 1, 2] - T[f, 0, 2]
    e2x, e2y, e2z = T[f, 2, 0] - T[f, 0, 0], T[f, 2, 1] - T[f, 0, 1], T[f, 2, 2] - T[f, 0, 2]
    px, py, pz = d[1] * e2z - d[2] * e2y, d[2] * e2x - d[0] * e2z, d[0] * e2y - d[1] * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return False
    inv = 1.0 / det
    tx, ty, tz = o[0] - T[f, 0, 0], o[1] - T[f, 0, 1], o[2] - T[f, 0, 2]
    u = (tx * px + ty * py + tz * pz) * inv
    if u < 0.0 or u > 1.0:
        return False
    qx, qy, qz = ty * e1z - tz * e1y, tz * e1x - tx * e1z, tx * e1y - ty * e1x
    v = (d[0] * qx + d[1] * qy + d[2] * qz) * inv
    if v < 0.0 or u + v > 1.0:
        return False
    return (e2x * qx + e2y * qy + e2z * qz) * inv > 0.0


@nb.njit(cache=True)
def _odd(o, d, T, order, lo, hi, child, start, count, stack, inv):
    """Whether the ray o + t d (t > 0) crosses the triangles an odd number of times."""
    for k in range(3):
        inv[k] = 1.0 / d[k]
    hits, top = 0, 1
    stack[0] = 0
    while top:
        top -= 1
        node = stack[top]
        if not _ray_meets(o, inv, lo, hi, node):
            continue
        if count[node] > 0:
            for t in range(start[node], start[node] + count[node]):
                if _crosses(o, d, T, order[t]):
                    hits += 1
            continue
        stack[top], stack[top + 1] = child[node], child[node] + 1
        top += 2
    return hits % 2 == 1


@nb.njit(parallel=True, cache=True)
def inside(P, T, order, lo, hi, child, start, count, rays, nchunks):
    """Per point of P (n, 3): at least two of the three ``rays`` (3, 3), each turned to whichever of its two
    senses leaves the mesh's box sooner (fewer boxes to cross), cross the triangles an odd number of times
    (the third ray only when the first two disagree)."""
    n = P.shape[0]
    out = np.zeros(n, np.bool_)
    step = (n + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        stack = np.empty(STACK, np.int32)
        o, d, inv = np.empty(3), np.empty(3), np.empty(3)
        for i in range(ch * step, min(n, (ch + 1) * step)):
            for k in range(3):
                o[k] = P[i, k]
            votes = 0
            for r in range(3):
                ahead, back = np.inf, np.inf  # how far along +d and -d the ray leaves the root box
                for k in range(3):
                    g = rays[r, k]
                    a, b = (hi[0, k] - o[k]) / g, (lo[0, k] - o[k]) / g
                    ahead, back = min(ahead, max(a, b)), min(back, -min(a, b))
                s = 1.0 if ahead <= back else -1.0
                for k in range(3):
                    d[k] = s * rays[r, k]
                votes += _odd(o, d, T, order, lo, hi, child, start, count, stack, inv)
                if r == 1 and votes != 1:
                    break
            out[i] = votes >= 2
    return out


class TriangleTree:
    """Exact nearest triangles of any points (see the module docstring); ``T``: (n, 3, 3) float64 triangles."""

    def __init__(self, T: np.ndarray) -> None:
        self.T = np.ascontiguousarray(T, dtype=np.float64)
        if self.T.ndim != 3 or self.T.shape[1:] != (3, 3) or len(self.T) == 0:
            raise ValueError("TriangleTree takes (n, 3, 3) triangles, n >= 1")
        self._nodes = build(self.T)  # (order, box_lo, box_hi, child, start, count)

    def nearest(self, P: np.ndarray, within: float = np.inf):
        """(face or -1, closest point, barycentric weights) for (N, 3) float64 points; -1 where no
        triangle is nearer than ``within``."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        limit2 = float(within) ** 2 if np.isfinite(within) else np.inf
        with PARALLEL:  # see _numba_cache.PARALLEL
            return query(P, self.T, *self._nodes, limit2, int(min(64, max(1, len(P) // 256))))

    def inside(self, P: np.ndarray) -> np.ndarray:
        """Whether each of the (N, 3) float64 points is inside the (closed) mesh, by ray parity (see the module
        docstring)."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        with PARALLEL:
            return inside(P, self.T, *self._nodes, RAYS, int(min(64, max(1, len(P) // 64))))
