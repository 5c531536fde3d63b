"""Independent brute-force reference for point-to-mesh signed distance (tests only).

Distance: for every triangle, project onto its plane; inside the triangle that is the closest
point, otherwise the closest of the three clamped segment projections (a different formulation
from the library's Voronoi-region code); minimum over triangles. Sign: generalized winding number
(sum of solid angles / 4 pi), exact inside/outside for a closed mesh. O(points x triangles).
"""

import numpy as np


def _seg(p, a, b):
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
    return a + ab * t[:, None]


def _closest_on_triangles(p, a, b, c):
    n = np.cross(b - a, c - a)
    nn = np.maximum(np.einsum("ij,ij->i", n, n), 1e-300)
    proj = p - n * (np.einsum("ij,ij->i", p - a, n) / nn)[:, None]
    inside = np.ones(len(a), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, proj - u), n) >= 0
    best = proj.copy()
    cands = [_seg(p, a, b), _seg(p, b, c), _seg(p, c, a)]
    d = np.stack([np.linalg.norm(x - p, axis=1) for x in cands])
    k = np.argmin(d, axis=0)
    edge = np.stack(cands)[k, np.arange(len(a))]
    best[~inside] = edge[~inside]
    return best


def unsigned_distance(points, V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.array([np.min(np.linalg.norm(_closest_on_triangles(p, a, b, c) - p, axis=1)) for p in points])


def winding_number(points, V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        x, y, z = a - p, b - p, c - p
        lx, ly, lz = (np.linalg.norm(t, axis=1) for t in (x, y, z))
        num = np.einsum("ij,ij->i", x, np.cross(y, z))
        den = (
            lx * ly * lz
            + np.einsum("ij,ij->i", x, y) * lz
            + np.einsum("ij,ij->i", y, z) * lx
            + np.einsum("ij,ij->i", z, x) * ly
        )
        out[i] = np.sum(2 * np.arctan2(num, den)) / (4 * np.pi)
    return out


def signed_distance(points, V, F):
    """Positive outside (winding number < 0.5), negative inside."""
    d = unsigned_distance(points, V, F)
    return np.where(winding_number(points, V, F) > 0.5, -d, d)
