"""Voxel bookkeeping for LiDAR odometry (compiled, numba): the first point of each voxel, and a capped voxel map
grouped by voxel that merges a frame in one pass and is searched as a :class:`.cells.CellGrid` without being
sorted again. Both hash voxels (MurmurHash3's finaliser, linear probing) instead of sorting keys: a frame's
thinning and its merge into the map are O(N), where ``np.unique`` and ``np.insert`` on the sorted map were
O(N log N) and a copy of the whole map per call (16 ms of a 42 ms frame at 80 m range).
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.cells import _home, _slot
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)

OFFSET = 1 << 20  # a map voxel's index per axis is kept as i + OFFSET in 21 bits: 2^20 voxels either way


@nb.njit(cache=True)
def _first_in_voxel(P, inv):
    n = P.shape[0]
    size = 1 << max(4, int(np.ceil(np.log2(2 * n + 16))))
    mask = size - 1
    cx, cy, cz = np.empty(size, np.int64), np.empty(size, np.int64), np.empty(size, np.int64)
    used = np.zeros(size, np.bool_)
    out = np.empty(n, np.int64)
    m = 0
    for r in range(n):
        i, j, k = int(np.floor(P[r, 0] * inv)), int(np.floor(P[r, 1] * inv)), int(np.floor(P[r, 2] * inv))
        s = _home(i * 73856093 ^ j * 19349663 ^ k * 83492791, mask)
        while used[s] and not (cx[s] == i and cy[s] == j and cz[s] == k):
            s = (s + 1) & mask
        if not used[s]:
            used[s], cx[s], cy[s], cz[s] = True, i, j, k
            out[m] = r
            m += 1
    return out[:m]


def first_in_voxel(P: np.ndarray, voxel: float) -> np.ndarray:
    """Indices of the first point in each voxel of side ``voxel``, in the points' order (any coordinates)."""
    P = np.ascontiguousarray(P, np.float64)
    return _first_in_voxel(P, 1.0 / float(voxel)) if len(P) else np.zeros(0, np.int64)


@nb.njit(cache=True, inline="always")
def _key(x, y, z, inv):
    i = int(np.floor(x * inv)) + OFFSET
    j = int(np.floor(y * inv)) + OFFSET
    k = int(np.floor(z * inv)) + OFFSET
    ok = 0 <= i < (1 << 21) and 0 <= j < (1 << 21) and 0 <= k < (1 << 21)
    return (i << 42) | (j << 21) | k, ok


@nb.njit(cache=True)
def _table(vkey, bits):
    """The open-addressing table of the voxels' keys: (keys by slot, voxel id by slot)."""
    mask = (1 << bits) - 1
    keys = np.full(1 << bits, -1, np.int64)
    vid = np.full(1 << bits, -1, np.int64)
    for v in range(vkey.shape[0]):
        s = _home(vkey[v], mask)
        while keys[s] != -1:
            s = (s + 1) & mask
        keys[s], vid[s] = vkey[v], v
    return keys, vid


@nb.njit(cache=True)
def _merge(points, vkey, vstart, vcount, P, origin, r2, inv, cap, bits):
    """One frame into the map: the map's points beyond the range dropped, the frame's points (in range) taken
    into their voxels up to ``cap`` a voxel, the first come kept; new voxels after the old. Returns the new
    (points, voxel keys, starts, counts) and whether every point's voxel index fit the key's range."""
    keys, vid = _table(vkey, bits)
    mask = (1 << bits) - 1
    nv = vkey.shape[0]
    keep = np.zeros(points.shape[0], np.bool_)
    have = np.zeros(nv + P.shape[0], np.int64)
    for v in range(nv):
        for r in range(vstart[v], vstart[v] + vcount[v]):
            dx, dy, dz = points[r, 0] - origin[0], points[r, 1] - origin[1], points[r, 2] - origin[2]
            if dx * dx + dy * dy + dz * dz <= r2:  # (False for NaN: such a row is dropped)
                keep[r] = True
                have[v] += 1
    newkey = np.empty(P.shape[0], np.int64)
    into = np.full(P.shape[0], -1, np.int64)
    fits, total = True, nv
    for r in range(P.shape[0]):
        dx, dy, dz = P[r, 0] - origin[0], P[r, 1] - origin[1], P[r, 2] - origin[2]
        if not dx * dx + dy * dy + dz * dz <= r2:  # beyond the range, or not finite
            continue
        key, ok = _key(P[r, 0], P[r, 1], P[r, 2], inv)
        if not ok:
            fits = False
            continue
        s = _slot(key, keys, mask)
        if s < 0:  # a voxel new to the map: into the table (it was sized for the frame's voxels too)
            s = _home(key, mask)
            while keys[s] != -1:
                s = (s + 1) & mask
            keys[s], vid[s] = key, total
            newkey[total - nv] = key
            total += 1
        v = vid[s]
        if have[v] < cap:
            have[v] += 1
            into[r] = v
    return _compact(points, keep, vstart, vcount, vkey, newkey, have, into, P, nv, total, fits)


@nb.njit(cache=True)
def _compact(points, keep, vstart, vcount, vkey, newkey, have, into, P, nv, total, fits):
    """The merged map written out voxel by voxel (empty voxels dropped): old points kept, then new ones."""
    start = np.empty(total + 1, np.int64)
    run = 0
    for v in range(total):
        start[v] = run
        run += have[v]
    start[total] = run
    out = np.empty((run, 3))
    fill = start[:total].copy()
    for v in range(nv):
        for r in range(vstart[v], vstart[v] + vcount[v]):
            if keep[r]:
                out[fill[v]] = points[r]
                fill[v] += 1
    for r in range(P.shape[0]):
        v = into[r]
        if v >= 0:
            out[fill[v]] = P[r]
            fill[v] += 1
    live = 0
    for v in range(total):
        live += have[v] > 0
    key, first, count = np.empty(live, np.int64), np.empty(live, np.int64), np.empty(live, np.int64)
    w = 0
    for v in range(total):
        if have[v] > 0:
            key[w] = vkey[v] if v < nv else newkey[v - nv]
            first[w], count[w] = start[v], have[v]
            w += 1
    return out, key, first, count, fits


@nb.njit(cache=True)
def _by_slot(vkey, first, count, bits):
    keys, vid = _table(vkey, bits)
    f, c = np.zeros(keys.shape[0], np.int64), np.zeros(keys.shape[0], np.int64)
    for s in range(keys.shape[0]):
        if vid[s] >= 0:
            f[s], c[s] = first[vid[s]], count[vid[s]]
    return keys, f, c


@nb.njit(cache=True)
def _halves(points, first, count, inv2):
    """Rows of the first point in each half-voxel (eight a voxel), voxel by voxel: the map's own grouping makes
    it one pass in cache, where hashing every point missed it."""
    out = np.empty(points.shape[0], np.int64)
    m = 0
    for v in range(first.shape[0]):
        seen = 0
        for r in range(first[v], first[v] + count[v]):
            i = int(np.floor(points[r, 0] * inv2)) & 1
            j = int(np.floor(points[r, 1] * inv2)) & 1
            k = int(np.floor(points[r, 2] * inv2)) & 1
            b = 1 << (i | (j << 1) | (k << 2))
            if not seen & b:
                seen |= b
                out[m] = r
                m += 1
    return out[:m]


def table_bits(n: int) -> int:
    """A table at most half full for ``n`` keys."""
    return max(4, int(np.ceil(np.log2(2 * n + 16))))


class VoxelMap:
    """Points grouped by voxel, at most ``cap`` a voxel: ``points`` (voxel after voxel), each voxel's packed key
    (index + OFFSET per axis, 21 bits each), ``first`` row and ``count``."""

    def __init__(self, voxel: float, cap: int) -> None:
        self.voxel, self.cap = float(voxel), int(cap)
        self.points = np.zeros((0, 3))
        self.key = self.first = self.count = np.zeros(0, np.int64)

    def add(self, P: np.ndarray, origin: np.ndarray, max_range: float) -> bool:
        """Merge world points in (those within ``max_range`` of ``origin``; the map's beyond it dropped);
        False when some point's voxel lies beyond the key's range (2^20 voxels from the origin: left out)."""
        P = np.ascontiguousarray(P, np.float64)
        bits = table_bits(len(self.key) + len(P))
        self.points, self.key, self.first, self.count, fits = _merge(
            self.points,
            self.key,
            self.first,
            self.count,
            P,
            np.asarray(origin, np.float64),
            float(max_range) ** 2,
            1.0 / self.voxel,
            self.cap,
            bits,
        )
        return bool(fits)

    def halves(self) -> np.ndarray:
        """The map thinned to the first point of each half-voxel (row indices)."""
        return _halves(self.points, self.first, self.count, 2.0 / self.voxel)

    def grid(self):
        """The map as a :class:`.cells.CellGrid` of cell = voxel (its rows are ``points``' own): the voxels
        hashed, nothing sorted."""
        return MapGrid(self)


class MapGrid:
    """A :class:`.cells.CellGrid` view of a :class:`VoxelMap` (the same search arguments; rows in map order)."""

    def __init__(self, m: VoxelMap) -> None:
        self.points, self.h = m.points, m.voxel
        self.lo = np.full(3, -OFFSET * m.voxel)
        self.dims = np.full(3, 1 << 21, np.int64)
        self.keys, self.first, self.count = _by_slot(m.key, m.first, m.count, table_bits(len(m.key)))
        self.mask = len(self.keys) - 1
        self.order = np.arange(len(m.points))

    def args(self) -> tuple:
        return self.points, self.lo, self.h, self.dims, self.keys, self.first, self.count, self.mask
