"""Compiled (numba) exact nearest-triangle search on a uniform grid, for points near a surface.

Each triangle is listed in every cell that its bounding box, grown by ``r``, overlaps; a point then
only tests the triangles of its own cell, in float64 (Ericson's closest point on a triangle),
skipping those whose bounding sphere is already farther than the best so far and starting from the
previous point's triangle (scans come in scan-line order). Any triangle closer than ``r`` to a
point is in that point's cell, so every answer below ``r`` is exact; points with nothing within
``r`` (or outside the grid) get face -1 and are left to the caller's fallback (scanqc.registration.kernels.bvh).
"""

from __future__ import annotations

import warnings

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.jit import nb

warnings.filterwarnings("ignore", module="numba")
find_shipped(__file__)  # a read-only install: its compiled kernels, where numba will look for them


@nb.njit(cache=True, inline="always")
def _edge_dots(abx, aby, abz, acx, acy, acz, qx, qy, qz):
    """Dot products of the offset q with the triangle's edges ab and ac."""
    return abx * qx + aby * qy + abz * qz, acx * qx + acy * qy + acz * qz


@nb.njit(cache=True, inline="always")
def closest(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p and its barycentric weights (Ericson's Voronoi-region
    test: the three vertex regions, then the three edge regions, else the interior)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    d1, d2 = _edge_dots(abx, aby, abz, acx, acy, acz, px - ax, py - ay, pz - az)
    d3, d4 = _edge_dots(abx, aby, abz, acx, acy, acz, px - bx, py - by, pz - bz)
    d5, d6 = _edge_dots(abx, aby, abz, acx, acy, acz, px - cx, py - cy, pz - cz)
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 1.0, 0.0, 0.0
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 0.0, 1.0, 0.0
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 0.0, 0.0, 1.0
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    # (an edge of zero length, in a degenerate triangle, has no region of its own: the other edges' hold)
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 != d3:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 1.0 - v, v, 0.0
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 != d6:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 1.0 - w, 0.0, w
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0 and (d4 - d3) + (d5 - d6) != 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 0.0, 1.0 - w, w
    den = va + vb + vc
    if den == 0.0:  # degenerate triangle: its first vertex
        return ax, ay, az, 1.0, 0.0, 0.0
    v, w = vb / den, vc / den
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 1.0 - v - w, v, w


@nb.njit(cache=True)
def cell_range(T, f, lo, h, dims, r):
    mn = np.empty(3, np.int64)
    mx = np.empty(3, np.int64)
    for k in range(3):
        a = min(T[f, 0, k], T[f, 1, k], T[f, 2, k]) - r
        b = max(T[f, 0, k], T[f, 1, k], T[f, 2, k]) + r
        mn[k] = max(0, int((a - lo[k]) / h))
        mx[k] = min(dims[k] - 1, int((b - lo[k]) / h))
    return mn, mx


@nb.njit(cache=True)
def build(T, lo, h, dims, r):
    counts = np.zeros(dims[0] * dims[1] * dims[2] + 1, np.int64)
    for f in range(T.shape[0]):
        mn, mx = cell_range(T, f, lo, h, dims, r)
        for i in range(mn[0], mx[0] + 1):
            for j in range(mn[1], mx[1] + 1):
                for k in range(mn[2], mx[2] + 1):
                    counts[(i * dims[1] + j) * dims[2] + k + 1] += 1
    off = np.cumsum(counts)
    idx = np.empty(off[-1], np.int32)
    fill = off[:-1].copy()
    for f in range(T.shape[0]):
        mn, mx = cell_range(T, f, lo, h, dims, r)
        for i in range(mn[0], mx[0] + 1):
            for j in range(mn[1], mx[1] + 1):
                for k in range(mn[2], mx[2] + 1):
                    c = (i * dims[1] + j) * dims[2] + k
                    idx[fill[c]] = f
                    fill[c] += 1
    return off, idx


@nb.njit(cache=True, inline="always")
def _nearest_one(px, py, pz, T, C, R, lo, h, dims, r, off, idx, prev):
    """(face or -1, closest point, barycentric weights) of one point: its cell's triangles, the
    previous point's first, those whose bounding sphere is beyond the best so far skipped."""
    bf = -1
    qx = qy = qz = w0 = w1 = w2 = 0.0
    if px < lo[0] or py < lo[1] or pz < lo[2]:
        return bf, qx, qy, qz, w0, w1, w2
    ci, cj, ck = int((px - lo[0]) / h), int((py - lo[1]) / h), int((pz - lo[2]) / h)
    if ci >= dims[0] or cj >= dims[1] or ck >= dims[2]:
        return bf, qx, qy, qz, w0, w1, w2
    c = (ci * dims[1] + cj) * dims[2] + ck
    best, root = r * r, r  # the best squared distance so far and its square root
    for t in range(off[c] - 1, off[c + 1]):
        if t < off[c]:  # first try the previous point's triangle
            if prev < 0:
                continue
            f = prev
        else:
            f = idx[t]
            if f == prev:
                continue
            dx, dy, dz = px - C[f, 0], py - C[f, 1], pz - C[f, 2]
            reach = R[f] + root  # no point of the triangle is nearer than best: |p - C| - R >= root (no sqrt here)
            if dx * dx + dy * dy + dz * dz >= reach * reach:
                continue
        x, y, z, u0, u1, u2 = closest(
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
        dd = (px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2
        if dd < best:
            best, bf, qx, qy, qz, w0, w1, w2 = dd, f, x, y, z, u0, u1, u2
            root = np.sqrt(dd)
    return bf, qx, qy, qz, w0, w1, w2


@nb.njit(parallel=True, cache=True)
def query(P, T, C, R, lo, h, dims, r, off, idx, nchunks):
    n = P.shape[0]
    face = np.full(n, -1, np.int64)
    Q = np.zeros((n, 3))
    W = np.zeros((n, 3))
    step = (n + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        prev = -1
        for i in range(ch * step, min(n, (ch + 1) * step)):
            bf, qx, qy, qz, w0, w1, w2 = _nearest_one(
                P[i, 0], P[i, 1], P[i, 2], T, C, R, lo, h, dims, r, off, idx, prev
            )
            if bf >= 0:
                face[i] = bf
                Q[i, 0], Q[i, 1], Q[i, 2] = qx, qy, qz
                W[i, 0], W[i, 1], W[i, 2] = w0, w1, w2
                prev = bf
    return face, Q, W


@nb.njit(parallel=True, cache=True)
def measure(
    P,
    origin,
    T,
    C,
    R,
    lo,
    h,
    dims,
    r,
    off,
    idx,
    F,
    face_n,
    edge_pn,
    edge_b,
    vert_pn,
    vert_b,
    flip,
    tiny,
    eps,
    nchunks,
    signed,
    closest_out,
    want_closest,
    face,
    uncertain,
    feature,
    face_map,
    map_faces,
):
    """:func:`query` and :func:`sign_and_flags` in one pass, written straight into the caller's arrays:
    points in the mesh's file frame (``origin`` subtracted here), closest points back in that frame;
    face -1 (and nothing else written) where the grid has no answer, else the triangle's index (with
    ``map_faces``, ``face_map`` of it: the input mesh's triangle); closest points only with ``want_closest``."""
    n = P.shape[0]
    step = (n + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        prev = -1
        for i in range(ch * step, min(n, (ch + 1) * step)):
            px, py, pz = P[i, 0] - origin[0], P[i, 1] - origin[1], P[i, 2] - origin[2]
            bf, qx, qy, qz, w0, w1, w2 = _nearest_one(px, py, pz, T, C, R, lo, h, dims, r, off, idx, prev)
            if bf < 0:
                face[i] = -1
                continue
            face[i] = face_map[bf] if map_faces else bf
            prev = bf
            d, sg, unc, feat = _sign_one(
                px - qx, py - qy, pz - qz, bf, w1, w2, F, face_n, edge_pn, edge_b, vert_pn, vert_b, flip, tiny, eps
            )
            signed[i], uncertain[i], feature[i] = sg, unc, feat  # (the distance is |signed|: DeviationField)
            if want_closest:
                closest_out[i, 0], closest_out[i, 1], closest_out[i, 2] = qx + origin[0], qy + origin[1], qz + origin[2]


class TriangleGrid:
    """Exact nearest triangles within ``r`` of query points (see the module docstring)."""

    MAX_CELLS = 4_000_000

    def __init__(self, V: np.ndarray, F: np.ndarray) -> None:
        T = np.ascontiguousarray(V[F], dtype=np.float64)
        self.T = T
        self.C = np.ascontiguousarray(T.mean(1))
        self.R = np.ascontiguousarray(np.max(np.linalg.norm(T - self.C[:, None], axis=2), axis=1))
        span = V.max(0) - V.min(0)
        h = float(np.mean(np.linalg.norm(T[:, 1] - T[:, 0], axis=1)))
        h = max(h, float(np.linalg.norm(span)) / 400.0, 1e-12)
        while True:
            r = 0.5 * h
            lo = V.min(0) - r
            dims = np.ceil((V.max(0) + r - lo) / h).astype(np.int64) + 1
            if int(np.prod(dims)) <= self.MAX_CELLS:
                break
            h *= 1.5
        self.h, self.r, self.lo, self.dims = h, r, lo, dims
        self.off, self.idx = build(T, lo, h, dims, r)

    def nearest(self, P: np.ndarray):
        """(face or -1, closest point, barycentric weights) for (N, 3) float64 points."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        with PARALLEL:  # see _numba_cache.PARALLEL
            return query(P, self.T, self.C, self.R, self.lo, self.h, self.dims, self.r, self.off, self.idx, 64)

    def measure(self, P: np.ndarray, origin, signs_args, out, face_map=None) -> None:
        """:func:`measure` (nearest triangle and signed distance at once) of (N, 3) points in the mesh's
        file frame into ``out`` (signed, closest or None, face, uncertain, feature); the faces through
        ``face_map`` when it is given."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        signed, closest, face, uncertain, feature = out
        want = closest is not None
        with PARALLEL:
            measure(
                P,
                np.asarray(origin, dtype=np.float64),
                self.T,
                self.C,
                self.R,
                self.lo,
                self.h,
                self.dims,
                self.r,
                self.off,
                self.idx,
                *signs_args,
                256,
                signed,
                closest if want else np.empty((1, 3)),
                want,
                face,
                uncertain,
                feature,
                np.zeros(1, face.dtype) if face_map is None else face_map,
                face_map is not None,
            )


def signs(*args):
    """:func:`sign_and_flags`, one launch at a time in the process (see ``_numba_cache.PARALLEL``)."""
    with PARALLEL:
        return sign_and_flags(*args)


@nb.njit(cache=True, inline="always")
def _sign_one(dx, dy, dz, f, u, v, F, face_n, edge_pn, edge_b, vert_pn, vert_b, flip, tiny, eps):
    """(distance, signed distance, uncertain, feature) of one offset (point - closest) on face f at
    barycentric (u, v): the sign from the pseudo-normal of the closest face, edge or vertex."""
    d = np.sqrt(dx * dx + dy * dy + dz * dz)
    w0 = 1.0 - u - v
    s0, s1, s2 = w0 < eps, u < eps, v < eps
    nz = int(s0) + int(s1) + int(s2)
    b = False
    feature = False
    if nz == 0:
        nx, ny, nzz = face_n[f, 0], face_n[f, 1], face_n[f, 2]
    elif nz == 1:  # on the edge opposite the vertex whose weight is ~0: local edge (i + 1) % 3
        k = 1 if s0 else (2 if s1 else 0)
        nx, ny, nzz = edge_pn[f, k, 0], edge_pn[f, k, 1], edge_pn[f, k, 2]
        b = edge_b[f, k]
        feature = True
    else:
        j = 0
        if u >= w0 and u >= v:
            j = 1
        elif v >= w0 and v >= u:
            j = 2
        vid = F[f, j]
        nx, ny, nzz = vert_pn[vid, 0], vert_pn[vid, 1], vert_pn[vid, 2]
        b = vert_b[vid]
        feature = True
    dot = dx * nx + dy * ny + dz * nzz
    s = flip if dot >= 0.0 else -flip
    return d, (s * d if d > tiny else 0.0), (b or (abs(dot) < 0.1 * d and d > tiny)), feature


@nb.njit(parallel=True, cache=True)
def sign_and_flags(P, Q, face, U, V2, F, face_n, edge_pn, edge_b, vert_pn, vert_b, flip, tiny, eps):
    """Per point: distance, sign from the pseudo-normal of the closest feature (face, edge or vertex,
    from the barycentric (u, v)), 'uncertain' (open border or near-tangent offset) and 'feature'
    (closest point on an edge or a vertex: the caller cross-checks those by ray parity)."""
    n = P.shape[0]
    dist = np.empty(n)
    signed = np.empty(n)
    uncertain = np.zeros(n, np.bool_)
    feature = np.zeros(n, np.bool_)
    for i in nb.prange(n):
        dist[i], signed[i], uncertain[i], feature[i] = _sign_one(
            P[i, 0] - Q[i, 0],
            P[i, 1] - Q[i, 1],
            P[i, 2] - Q[i, 2],
            face[i],
            U[i],
            V2[i],
            F,
            face_n,
            edge_pn,
            edge_b,
            vert_pn,
            vert_b,
            flip,
            tiny,
            eps,
        )
    return dist, signed, uncertain, feature
