"""M3C2's two neighbourhood queries on a hashed uniform grid (compiled, numba): the points of a cloud in a
cylinder along a direction (their positions along it: mean and spread, or median and interquartile range),
and the covariance of the points in balls of several radii about a point (the normal at each scale).

Points are sorted by cell and the occupied cells kept in an open-addressing hash table, so memory follows
the points, not the box. A cylinder of radius r and half-length L is walked in 2K + 1 steps of s = L / K
<= r along its axis; step k visits the cells meeting the ball of radius sqrt(r^2 + s^2 / 4) about its
centre, and takes a point only if k is the step nearest the point's axial position: every point of the
cylinder is counted exactly once, and a cylinder across a surface costs a few cells, not its whole box.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)

BITS = 21  # bits of a cell index per axis in a cell's key
GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@nb.njit(cache=True, inline="always")
def _slot(key, keys, mask):
    """Slot of ``key`` in the table, or -1 (linear probing from the key's Fibonacci hash)."""
    s = np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(20)) & mask
    while True:
        k = keys[s]
        if k == key:
            return s
        if k == -1:
            return -1
        s = (s + 1) & mask


@nb.njit(cache=True)
def _table(ukeys, starts, bits):
    size = 1 << bits
    mask = size - 1
    keys = np.full(size, -1, np.int64)
    first = np.zeros(size, np.int64)
    count = np.zeros(size, np.int64)
    for u in range(ukeys.shape[0]):
        key = ukeys[u]
        s = np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(20)) & mask
        while keys[s] != -1:
            s = (s + 1) & mask
        keys[s], first[s], count[s] = key, starts[u], starts[u + 1] - starts[u]
    return keys, first, count


class CellGrid:
    """Points sorted into cubes of side ``h`` and the occupied cubes hashed (see the module's text)."""

    def __init__(self, points: np.ndarray, h: float) -> None:
        P = np.asarray(points, dtype=np.float64)
        if len(P) == 0 or not (np.isfinite(h) and h > 0) or not np.all(np.isfinite(P)):
            raise ValueError("a cell grid takes finite points and a positive cell size")
        self.lo = P.min(axis=0)
        self.h = float(h)
        dims = np.floor((P.max(axis=0) - self.lo) / h).astype(np.int64) + 1
        if np.any(dims >= 1 << BITS):
            raise ValueError(f"the cell size {h:g} is too small for the points' extent (over {1 << BITS} cells)")
        self.dims = dims
        c = np.minimum(np.floor((P - self.lo) / h).astype(np.int64), dims - 1)
        key = (c[:, 0] << (2 * BITS)) | (c[:, 1] << BITS) | c[:, 2]
        order = np.argsort(key, kind="stable")
        key = key[order]
        self.points = np.ascontiguousarray(P[order])
        self.order = order  # row of the input each sorted point came from
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        bits = max(4, int(np.ceil(np.log2(2 * len(first) + 1))))
        self.keys, self.first, self.count = _table(key[first], np.r_[first, len(key)].astype(np.int64), bits)
        self.mask = (1 << bits) - 1

    def args(self) -> tuple:
        return self.points, self.lo, self.h, self.dims, self.keys, self.first, self.count, self.mask


@nb.njit(cache=True, inline="always")
def _range(q, R, lo, h, dim):
    a = int(np.floor((q - R - lo) / h))
    b = int(np.floor((q + R - lo) / h))
    return max(a, 0), min(b, dim - 1)


@nb.njit(cache=True)
def _in_cylinder(c, n, r, half, S, lo, h, dims, keys, first, count, mask, buf):
    """Axial positions of the points of S in the cylinder (centre c, unit axis n) into ``buf`` (grown as
    needed); returns (buf, how many)."""
    K = max(1, int(np.ceil(half / r))) if half > 0 else 1
    s = half / K if half > 0 else 0.0
    R = np.sqrt(r * r + 0.25 * s * s) * (1.0 + 1e-9) + 1e-300
    r2 = r * r
    m = 0
    for k in range(2 * K + 1 if half > 0 else 1):
        t0 = -half + k * s
        qx, qy, qz = c[0] + t0 * n[0], c[1] + t0 * n[1], c[2] + t0 * n[2]
        x0, x1 = _range(qx, R, lo[0], h, dims[0])
        y0, y1 = _range(qy, R, lo[1], h, dims[1])
        z0, z1 = _range(qz, R, lo[2], h, dims[2])
        for ix in range(x0, x1 + 1):
            for iy in range(y0, y1 + 1):
                for iz in range(z0, z1 + 1):
                    sl = _slot((ix << 42) | (iy << 21) | iz, keys, mask)
                    if sl < 0:
                        continue
                    for j in range(first[sl], first[sl] + count[sl]):
                        dx, dy, dz = S[j, 0] - c[0], S[j, 1] - c[1], S[j, 2] - c[2]
                        t = dx * n[0] + dy * n[1] + dz * n[2]
                        if t < -half or t > half or dx * dx + dy * dy + dz * dz - t * t > r2:
                            continue
                        if half > 0 and min(2 * K, max(0, int(np.floor((t + half) / s + 0.5)))) != k:
                            continue
                        if m == buf.shape[0]:
                            grown = np.empty(2 * m, np.float64)
                            grown[:m] = buf
                            buf = grown
                        buf[m] = t
                        m += 1
    return buf, m


@nb.njit(cache=True, inline="always")
def _summary(buf, m, median):
    """(centre, spread) of buf[:m]: mean and sample standard deviation, or median and interquartile range."""
    if m == 0:
        return np.nan, np.nan
    v = buf[:m]
    if median:
        v = np.sort(v)
        mid = 0.5 * (v[(m - 1) // 2] + v[m // 2])
        if m < 2:
            return mid, np.nan
        return mid, np.quantile(v, 0.75) - np.quantile(v, 0.25)
    mean = v.sum() / m
    if m < 2:
        return mean, np.nan
    return mean, np.sqrt(((v - mean) ** 2).sum() / (m - 1))


@nb.njit(parallel=True, cache=True)
def cylinder_stats(C, N, r, half, median, S, lo, h, dims, keys, first, count, mask, nchunks):
    """(M, 2) centre and spread of the axial positions, (M,) count, of the points of S in each core point's
    cylinder (NaN where none, or a spread of fewer than two points; rows of N that are NaN are skipped)."""
    M = C.shape[0]
    out = np.full((M, 2), np.nan)
    cnt = np.zeros(M, np.int64)
    step = (M + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        buf = np.empty(256, np.float64)
        for i in range(ch * step, min(M, (ch + 1) * step)):
            if not (N[i, 0] == N[i, 0]):
                continue
            buf, m = _in_cylinder(C[i], N[i], r, half, S, lo, h, dims, keys, first, count, mask, buf)
            cnt[i] = m
            out[i, 0], out[i, 1] = _summary(buf, m, median)
    return out, cnt


@nb.njit(cache=True)
def _ball_sums(c, radii, S, lo, h, dims, keys, first, count, mask, acc):
    """acc[s] = (n, sums of x, y, z, xx, xy, xz, yy, yz, zz) of the points within radii[s] of c (offsets from c)."""
    acc[:] = 0.0
    R = radii[-1]
    x0, x1 = _range(c[0], R, lo[0], h, dims[0])
    y0, y1 = _range(c[1], R, lo[1], h, dims[1])
    z0, z1 = _range(c[2], R, lo[2], h, dims[2])
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            for iz in range(z0, z1 + 1):
                sl = _slot((ix << 42) | (iy << 21) | iz, keys, mask)
                if sl < 0:
                    continue
                for j in range(first[sl], first[sl] + count[sl]):
                    dx, dy, dz = S[j, 0] - c[0], S[j, 1] - c[1], S[j, 2] - c[2]
                    d2 = dx * dx + dy * dy + dz * dz
                    for s in range(radii.shape[0]):
                        if d2 <= radii[s] * radii[s]:
                            a = acc[s]
                            a[0] += 1.0
                            a[1] += dx
                            a[2] += dy
                            a[3] += dz
                            a[4] += dx * dx
                            a[5] += dx * dy
                            a[6] += dx * dz
                            a[7] += dy * dy
                            a[8] += dy * dz
                            a[9] += dz * dz


@nb.njit(parallel=True, cache=True)
def ball_normals(C, radii, S, lo, h, dims, keys, first, count, mask, nchunks):
    """Per core point, over radii (ascending): the least-squares plane's normal of the points within the radius
    where they are most planar (least surface variation l3 / (l1 + l2 + l3)), its radius's index and the
    number of points (normal NaN where no radius holds three points)."""
    M = C.shape[0]
    normals = np.full((M, 3), np.nan)
    which = np.full(M, -1, np.int64)
    used = np.zeros(M, np.int64)
    step = (M + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        acc = np.zeros((radii.shape[0], 10))
        cov = np.zeros((3, 3))
        for i in range(ch * step, min(M, (ch + 1) * step)):
            _ball_sums(C[i], radii, S, lo, h, dims, keys, first, count, mask, acc)
            best = np.inf
            for s in range(radii.shape[0]):
                a = acc[s]
                n = a[0]
                if n < 3:
                    continue
                mx, my, mz = a[1] / n, a[2] / n, a[3] / n
                cov[0, 0], cov[0, 1], cov[0, 2] = a[4] / n - mx * mx, a[5] / n - mx * my, a[6] / n - mx * mz
                cov[1, 1], cov[1, 2], cov[2, 2] = a[7] / n - my * my, a[8] / n - my * mz, a[9] / n - mz * mz
                cov[1, 0], cov[2, 0], cov[2, 1] = cov[0, 1], cov[0, 2], cov[1, 2]
                w, v = np.linalg.eigh(cov)
                total = w[0] + w[1] + w[2]
                if not total > 0:
                    continue
                var = max(w[0], 0.0) / total
                if var < best:
                    best = var
                    normals[i, 0], normals[i, 1], normals[i, 2] = v[0, 0], v[1, 0], v[2, 0]
                    which[i], used[i] = s, np.int64(n)
    return normals, which, used


def cylinders(grid: CellGrid, C: np.ndarray, N: np.ndarray, radius: float, half: float, median: bool):
    """:func:`cylinder_stats` over a :class:`CellGrid`, one parallel launch at a time in the process."""
    with PARALLEL:
        return cylinder_stats(
            np.ascontiguousarray(C, np.float64),
            np.ascontiguousarray(N, np.float64),
            float(radius),
            float(half),
            bool(median),
            *grid.args(),
            64,
        )


def normals(grid: CellGrid, C: np.ndarray, radii) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ball_normals` over a :class:`CellGrid` (its cells at least the largest radius wide)."""
    with PARALLEL:
        return ball_normals(
            np.ascontiguousarray(C, np.float64), np.asarray(sorted(radii), np.float64), *grid.args(), 64
        )


@nb.njit(cache=True)
def propagate(P, N, nbr, order):
    """Flip normals in place so that neighbours agree, breadth first from each point of ``order`` not yet
    reached (the caller orients those seeds). A neighbour is followed only along the surface (its offset
    within 60 degrees of the tangent plane), so a thin part's other side is never taken for this one."""
    M = N.shape[0]
    seen = np.zeros(M, np.bool_)
    queue = np.empty(M, np.int64)
    for s in order:
        if seen[s] or not (N[s, 0] == N[s, 0]):
            continue
        seen[s] = True
        head, tail = 0, 1
        queue[0] = s
        while head < tail:
            i = queue[head]
            head += 1
            for j in nbr[i]:
                if j < 0 or j >= M or seen[j] or not (N[j, 0] == N[j, 0]):
                    continue
                ox, oy, oz = P[j, 0] - P[i, 0], P[j, 1] - P[i, 1], P[j, 2] - P[i, 2]
                along = ox * N[i, 0] + oy * N[i, 1] + oz * N[i, 2]
                if along * along > 0.75 * (ox * ox + oy * oy + oz * oz):
                    continue
                if N[i, 0] * N[j, 0] + N[i, 1] * N[j, 1] + N[i, 2] * N[j, 2] < 0:
                    N[j, 0], N[j, 1], N[j, 2] = -N[j, 0], -N[j, 1], -N[j, 2]
                seen[j] = True
                queue[tail] = j
                tail += 1
