"""M3C2's two neighbourhood queries on a hashed uniform grid (compiled, numba): the points of a cloud in a
cylinder along a direction (their positions along it: mean and spread, or median and interquartile range),
and the covariance of the points in balls of several radii about a point (the normal at each scale).

Both search a :class:`.cells.CellGrid`. A cylinder visits each cell of its bounding box once, and looks up
only those that can meet it (their centre within half a cell diagonal of it): every point is tested once, and
a cylinder across a surface costs the few occupied cells it crosses.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.cells import CellGrid, _box_d2, _range, _slot
from scanqc.registration.kernels.eig3 import eigh3
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True)
def _in_cylinder(c, n, r, half, S, lo, h, dims, keys, first, count, mask, buf):
    """Axial positions of the points of S in the cylinder (centre c, unit axis n, radius r, half-length
    ``half``) into ``buf`` (grown as needed); returns (buf, how many). The cells of the cylinder's bounding box
    are visited once each, and only those whose centre lies within half a cell diagonal of the cylinder."""
    reach = 0.8660254037844387 * h  # half a cell's diagonal
    r2 = r * r
    m = 0
    box = np.empty((3, 2), np.int64)
    for a in range(3):
        e = abs(n[a]) * half + r * np.sqrt(max(0.0, 1.0 - n[a] * n[a]))
        box[a, 0], box[a, 1] = _range(c[a], e, lo[a], h, dims[a])
    for ix in range(box[0, 0], box[0, 1] + 1):
        ox = lo[0] + (ix + 0.5) * h - c[0]
        for iy in range(box[1, 0], box[1, 1] + 1):
            oy = lo[1] + (iy + 0.5) * h - c[1]
            for iz in range(box[2, 0], box[2, 1] + 1):
                oz = lo[2] + (iz + 0.5) * h - c[2]
                t = ox * n[0] + oy * n[1] + oz * n[2]
                if t > half + reach or t < -half - reach:
                    continue
                if ox * ox + oy * oy + oz * oz - t * t > (r + reach) * (r + reach):
                    continue
                sl = _slot((ix << 42) | (iy << 21) | iz, keys, mask)
                if sl < 0:
                    continue
                for j in range(first[sl], first[sl] + count[sl]):
                    dx, dy, dz = S[j, 0] - c[0], S[j, 1] - c[1], S[j, 2] - c[2]
                    tj = dx * n[0] + dy * n[1] + dz * n[2]
                    if tj < -half or tj > half or dx * dx + dy * dy + dz * dz - tj * tj > r2:
                        continue
                    if m == buf.shape[0]:
                        grown = np.empty(2 * m, np.float64)
                        grown[:m] = buf
                        buf = grown
                    buf[m] = tj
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
                if _box_d2(c[0], c[1], c[2], ix, iy, iz, lo, h) > R * R:
                    continue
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
        cov, A, v, w = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3)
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
                eigh3(cov, A, v, w)  # (Jacobi, as exact as LAPACK's eigh; a LAPACK call per point took 5 us)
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
