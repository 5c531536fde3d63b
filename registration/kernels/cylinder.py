"""M3C2's two neighbourhood queries on a hashed uniform grid (compiled, numba): the points of a cloud in a
cylinder along a direction (their positions along it: mean and spread, or median and interquartile range),
and the covariance of the points in balls of several radii about a point (the normal at each scale).

Both search a :class:`.cells.CellGrid` built with octants. A cylinder visits each cell of its bounding box
once, looks up only those that can meet it (their centre within half a cell diagonal of it) and reads only the
eighths of those that can: every point is tested once, and a cylinder across a surface costs the few occupied
cells it crosses. The point tests have no branch to mispredict (a point outside adds nothing).
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.cells import CellGrid, _box_d2, _range, _slot
from scanqc.registration.kernels.eig3 import smallest3
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True, inline="always")
def _meets(ox, oy, oz, n, half, r, reach):
    """Whether a box whose centre is (ox, oy, oz) from the cylinder's centre, ``reach`` its half diagonal, can
    hold a point of the cylinder (axis n, half-length ``half``, radius r): conservative, never the other way."""
    t = ox * n[0] + oy * n[1] + oz * n[2]
    if t > half + reach or t < -half - reach:
        return False
    return ox * ox + oy * oy + oz * oz - t * t <= (r + reach) * (r + reach)


@nb.njit(cache=True, inline="always")
def _extent(na, half, r):
    """Half the cylinder's extent along an axis whose cosine with its own is ``na``."""
    return abs(na) * half + r * np.sqrt(max(0.0, 1.0 - na * na))


@nb.njit(cache=True, inline="always")
def _in_cylinder(c, n, r, half, S, lo, h, dims, keys, first, count, mask, octs, buf):
    """Axial positions of the points of S in the cylinder (centre c, unit axis n, radius r, half-length
    ``half``) into ``buf``; returns how many, or -1 where ``buf`` is too short (:func:`_cylinder` grows it
    and asks again, so that no array is reassigned in this loop). The cells of the cylinder's
    bounding box are visited once each, those whose box can meet the cylinder looked up, and of those only the
    eighths that can meet it read (bunny: 124 points tested a cylinder for 18 inside, against 309 without the
    eighths)."""
    reach = 0.8660254037844387 * h * (1.0 + 1e-9)  # half a cell's diagonal (and a hair, for rounding)
    r2 = r * r
    m = 0
    x0, x1 = _range(c[0], _extent(n[0], half, r), lo[0], h, dims[0])  # the cylinder's box, in cells
    y0, y1 = _range(c[1], _extent(n[1], half, r), lo[1], h, dims[1])
    z0, z1 = _range(c[2], _extent(n[2], half, r), lo[2], h, dims[2])
    for ix in range(x0, x1 + 1):
        ox = lo[0] + (ix + 0.5) * h - c[0]
        for iy in range(y0, y1 + 1):
            oy = lo[1] + (iy + 0.5) * h - c[1]
            for iz in range(z0, z1 + 1):
                oz = lo[2] + (iz + 0.5) * h - c[2]
                if not _meets(ox, oy, oz, n, half, r, reach):
                    continue
                sl = _slot((ix << 42) | (iy << 21) | iz, keys, mask)
                if sl < 0:
                    continue
                for o in range(8):
                    if octs[sl, o] == octs[sl, o + 1]:
                        continue
                    qx = ox + (((o >> 2) & 1) - 0.5) * 0.5 * h
                    qy = oy + (((o >> 1) & 1) - 0.5) * 0.5 * h
                    qz = oz + ((o & 1) - 0.5) * 0.5 * h
                    if not _meets(qx, qy, qz, n, half, r, 0.5 * reach):
                        continue
                    a0, a1 = octs[sl, o], octs[sl, o + 1]
                    if m + (a1 - a0) > buf.shape[0]:
                        return -1
                    for j in range(a0, a1):  # branch-free: a point's position is written, and kept if inside
                        dx, dy, dz = S[j, 0] - c[0], S[j, 1] - c[1], S[j, 2] - c[2]
                        tj = dx * n[0] + dy * n[1] + dz * n[2]
                        buf[m] = tj
                        inside = (tj >= -half) & (tj <= half) & (dx * dx + dy * dy + dz * dz - tj * tj <= r2)
                        m += 1 if inside else 0
    return m


@nb.njit(cache=True, inline="always")
def _cylinder(c, n, r, half, S, lo, h, dims, keys, first, count, mask, octs, buf):
    """:func:`_in_cylinder`, ``buf`` doubled until it holds every point tested: (buf, how many)."""
    m = _in_cylinder(c, n, r, half, S, lo, h, dims, keys, first, count, mask, octs, buf)
    while m < 0:
        buf = np.empty(2 * buf.shape[0], np.float64)
        m = _in_cylinder(c, n, r, half, S, lo, h, dims, keys, first, count, mask, octs, buf)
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
    total = 0.0
    for k in range(m):  # (numpy's sum in the same order, without a temporary array a cylinder)
        total += buf[k]
    mean = total / m
    if m < 2:
        return mean, np.nan
    sq = 0.0
    for k in range(m):
        sq += (buf[k] - mean) ** 2
    return mean, np.sqrt(sq / (m - 1))


@nb.njit(parallel=True, cache=True)
def cylinder_stats(C, N, r, half, median, S, lo, h, dims, keys, first, count, mask, octs, nchunks):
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
            buf, m = _cylinder(C[i], N[i], r, half, S, lo, h, dims, keys, first, count, mask, octs, buf)
            cnt[i] = m
            out[i, 0], out[i, 1] = _summary(buf, m, median)
    return out, cnt


@nb.njit(cache=True, inline="always")
def _add(a, dx, dy, dz):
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


@nb.njit(cache=True, fastmath={"reassoc", "contract", "nsz"})
def _ball_sums(c, radii, S, lo, h, dims, keys, first, count, mask, octs, acc):
    """acc[s] = (n, sums of x, y, z, xx, xy, xz, yy, yz, zz) of the points within radii[s] of c (offsets from c);
    of each cell the ball's box meets, only the eighths it meets are read. The sums may be reassociated (so the
    compiler vectorises them: 11.2 -> 9.0 ms a bunny's 10,000 balls on one thread; the normals move by 8e-15)."""
    acc[:] = 0.0
    nr = radii.shape[0]
    R = radii[-1]
    RR, R2 = R * R, R * R * (1.0 + 1e-9)  # (a hair, for rounding: the points' own test is exact)
    n = sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0  # the largest ball's sums, kept in registers
    q = 0.5 * h
    x0, x1 = _range(c[0], R, lo[0], h, dims[0])
    y0, y1 = _range(c[1], R, lo[1], h, dims[1])
    z0, z1 = _range(c[2], R, lo[2], h, dims[2])
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            for iz in range(z0, z1 + 1):
                if _box_d2(c[0], c[1], c[2], ix, iy, iz, lo, h) > R2:
                    continue
                sl = _slot((ix << 42) | (iy << 21) | iz, keys, mask)
                if sl < 0:
                    continue
                for o in range(8):
                    if octs[sl, o] == octs[sl, o + 1]:
                        continue
                    jx, jy, jz = 2 * ix + ((o >> 2) & 1), 2 * iy + ((o >> 1) & 1), 2 * iz + (o & 1)
                    if _box_d2(c[0], c[1], c[2], jx, jy, jz, lo, q) > R2:  # the eighth, a cell of side h / 2
                        continue
                    for j in range(octs[sl, o], octs[sl, o + 1]):
                        dx, dy, dz = S[j, 0] - c[0], S[j, 1] - c[1], S[j, 2] - c[2]
                        d2 = dx * dx + dy * dy + dz * dz
                        wt = 1.0 if d2 <= RR else 0.0  # branch-free: a point outside adds zeros
                        ex, ey, ez = wt * dx, wt * dy, wt * dz
                        n, sx, sy, sz = n + wt, sx + ex, sy + ey, sz + ez
                        sxx, sxy, sxz = sxx + ex * dx, sxy + ex * dy, sxz + ex * dz
                        syy, syz, szz = syy + ey * dy, syz + ey * dz, szz + ez * dz
                        if nr > 1 and wt > 0.0:
                            for k in range(nr - 1):  # the smaller balls (several normal scales)
                                if d2 <= radii[k] * radii[k]:
                                    _add(acc[k], dx, dy, dz)
    a = acc[nr - 1]
    a[0], a[1], a[2], a[3], a[4] = n, sx, sy, sz, sxx
    a[5], a[6], a[7], a[8], a[9] = sxy, sxz, syy, syz, szz


@nb.njit(parallel=True, cache=True)
def ball_normals(C, radii, S, lo, h, dims, keys, first, count, mask, octs, nchunks):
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
            _ball_sums(C[i], radii, S, lo, h, dims, keys, first, count, mask, octs, acc)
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
                lam, x, y, z, total = smallest3(cov, A, v, w)  # (a LAPACK call per point took 5 us)
                if not total > 0:
                    continue
                var = max(lam, 0.0) / total
                if var < best:
                    best = var
                    normals[i, 0], normals[i, 1], normals[i, 2] = x, y, z
                    which[i], used[i] = s, np.int64(n)
    return normals, which, used


def _octants(grid: CellGrid) -> np.ndarray:
    if grid.octs is None:
        raise ValueError("M3C2's searches take a grid built with octants=True")
    return grid.octs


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
            _octants(grid),
            64,
        )


def normals(grid: CellGrid, C: np.ndarray, radii) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ball_normals` over a :class:`CellGrid` built with octants (any cell size; M3C2 uses one to four
    times the largest radius)."""
    with PARALLEL:
        return ball_normals(
            np.ascontiguousarray(C, np.float64), np.asarray(sorted(radii), np.float64), *grid.args(), _octants(grid), 64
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
