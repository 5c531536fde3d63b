"""A uniform grid over points, hashed (compiled, numba): the points sorted by cell and the occupied cells in an
open-addressing table (Fibonacci hashing, linear probing), so memory follows the points, not their box. M3C2's
neighbourhoods (:mod:`.cylinder`) and the exact nearest neighbour (:func:`nearest`) search it.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.jit import nb

nb.config.THREADING_LAYER = "workqueue"  # no TBB probe (and its warning), as the other parallel kernels
find_shipped(__file__)

BITS = 21  # bits of a cell index per axis in a cell's key


@nb.njit(cache=True, inline="always")
def _slot(key, keys, mask):
    """Slot of ``key`` in the table, or -1 (linear probing from the key's Fibonacci hash)."""
    s = _home(key, mask)
    while True:
        k = keys[s]
        if k == key:
            return s
        if k == -1:
            return -1
        s = (s + 1) & mask


@nb.njit(cache=True, inline="always")
def _home(key, mask):
    return np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(20)) & mask


@nb.njit(cache=True)
def _insert_all(cell, bits):
    """The table of the distinct keys of ``cell`` (doubled whenever half full) and each row's slot."""
    while True:
        size = 1 << bits
        mask = size - 1
        keys = np.full(size, -1, np.int64)
        slot = np.empty(cell.shape[0], np.int64)
        used, full = 0, False
        for i in range(cell.shape[0]):
            key = cell[i]
            s = _home(key, mask)
            while keys[s] != -1 and keys[s] != key:
                s = (s + 1) & mask
            if keys[s] == -1:
                keys[s] = key
                used += 1
                if 2 * used > size:
                    full = True
                    break
            slot[i] = s
        if not full:
            return keys, slot, bits
        bits += 1


@nb.njit(cache=True)
def _bucket(P, lo, h, dims, bits):
    """Counting sort of the points by cell through the hash table: (keys, first, count, order, sorted points)."""
    n = P.shape[0]
    cell = np.empty(n, np.int64)
    for i in range(n):
        c0 = min(int(np.floor((P[i, 0] - lo[0]) / h)), dims[0] - 1)
        c1 = min(int(np.floor((P[i, 1] - lo[1]) / h)), dims[1] - 1)
        c2 = min(int(np.floor((P[i, 2] - lo[2]) / h)), dims[2] - 1)
        cell[i] = (c0 << 42) | (c1 << 21) | c2
    keys, slot, bits = _insert_all(cell, bits)
    count = np.zeros(keys.shape[0], np.int64)
    for i in range(n):
        count[slot[i]] += 1
    first = np.zeros(keys.shape[0], np.int64)
    run = 0
    for s in range(keys.shape[0]):
        first[s] = run
        run += count[s]
    fill = first.copy()
    order = np.empty(n, np.int64)
    S = np.empty((n, 3))
    for i in range(n):
        j = fill[slot[i]]
        fill[slot[i]] = j + 1
        order[j] = i
        S[j, 0], S[j, 1], S[j, 2] = P[i, 0], P[i, 1], P[i, 2]
    return keys, first, count, order, S, bits


class CellGrid:
    """Points sorted into cubes of side ``h`` and the occupied cubes hashed (see the module's text): one
    counting sort through the table, O(N) (an argsort of the cells' keys took 2.5 times as long at 1 M)."""

    def __init__(self, points: np.ndarray, h: float) -> None:
        P = np.ascontiguousarray(points, dtype=np.float64)
        if len(P) == 0 or not (np.isfinite(h) and h > 0) or not np.all(np.isfinite(P)):
            raise ValueError("a cell grid takes finite points and a positive cell size")
        self.lo = P.min(axis=0)
        self.h = float(h)
        dims = np.floor((P.max(axis=0) - self.lo) / h).astype(np.int64) + 1
        if np.any(dims >= 1 << BITS):
            raise ValueError(f"the cell size {h:g} is too small for the points' extent (over {1 << BITS} cells)")
        self.dims = dims
        guess = max(4, int(np.ceil(np.log2(2 * min(len(P), int(np.prod(dims.astype(float)))) // 8 + 16))))
        self.keys, self.first, self.count, self.order, self.points, bits = _bucket(P, self.lo, self.h, dims, guess)
        self.mask = (1 << bits) - 1

    def args(self) -> tuple:
        return self.points, self.lo, self.h, self.dims, self.keys, self.first, self.count, self.mask


@nb.njit(cache=True, inline="always")
def _range(q, R, lo, h, dim):
    a = int(np.floor((q - R - lo) / h))
    b = int(np.floor((q + R - lo) / h))
    return max(a, 0), min(b, dim - 1)


@nb.njit(cache=True, inline="always")
def _box_d2(qx, qy, qz, ix, iy, iz, lo, h):
    """Squared distance from q to the box of cell (ix, iy, iz)."""
    ax, ay, az = lo[0] + ix * h, lo[1] + iy * h, lo[2] + iz * h
    dx = max(0.0, ax - qx, qx - ax - h)
    dy = max(0.0, ay - qy, qy - ay - h)
    dz = max(0.0, az - qz, qz - az - h)
    return dx * dx + dy * dy + dz * dz


@nb.njit(cache=True)
def _nearest_one(qx, qy, qz, S, lo, h, dims, keys, first, count, mask, rings, bound2):
    """(squared distance, row) of the nearest point of S to q, searching rings of cells about q's cell outward
    and stopping once no cell left can hold a nearer point; (inf, -1) when none is found within ``rings`` rings
    (the caller's fallback) or within sqrt(bound2)."""
    fx, fy, fz = (qx - lo[0]) / h, (qy - lo[1]) / h, (qz - lo[2]) / h
    cx, cy, cz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
    # how far q is inside its own cell: a ring L away holds nothing nearer than L cells less this
    inner = min(fx - cx, cx + 1 - fx, fy - cy, cy + 1 - fy, fz - cz, cz + 1 - fz) * h
    best, arg = np.inf, -1
    for L in range(rings + 1):
        for ix in range(cx - L, cx + L + 1):
            if ix < 0 or ix >= dims[0]:
                continue
            edge_x = ix == cx - L or ix == cx + L
            for iy in range(cy - L, cy + L + 1):
                if iy < 0 or iy >= dims[1]:
                    continue
                edge_y = edge_x or iy == cy - L or iy == cy + L
                for iz in range(cz - L, cz + L + 1):
                    if iz < 0 or iz >= dims[2] or not (edge_y or iz == cz - L or iz == cz + L):
                        continue
                    if L > 0 and _box_d2(qx, qy, qz, ix, iy, iz, lo, h) >= best:
                        continue  # the whole cell is farther than the best so far
                    sl = _slot((ix << 42) | (iy << 21) | iz, keys, mask)
                    if sl < 0:
                        continue
                    for j in range(first[sl], first[sl] + count[sl]):
                        dx, dy, dz = S[j, 0] - qx, S[j, 1] - qy, S[j, 2] - qz
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best:
                            best, arg = d2, j
        reach = L * h + inner  # every point not yet seen is at least this far
        if best <= reach * reach or bound2 < reach * reach:
            break
    if best > bound2 or best > (rings * h + inner) ** 2:
        return np.inf, -1
    return best, arg


@nb.njit(parallel=True, cache=True)
def nearest_rows(Q, S, lo, h, dims, keys, first, count, mask, rings, bound2, nchunks):
    M = Q.shape[0]
    d2 = np.full(M, np.inf)
    row = np.full(M, -1, np.int64)
    step = (M + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        for i in range(ch * step, min(M, (ch + 1) * step)):
            d2[i], row[i] = _nearest_one(
                Q[i, 0], Q[i, 1], Q[i, 2], S, lo, h, dims, keys, first, count, mask, rings, bound2
            )
    return d2, row


def nearest(grid: CellGrid, Q: np.ndarray, *, rings: int = 3, bound: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """(squared distance, index into the grid's input points) of each query's exact nearest point, or (inf, -1)
    where it lies beyond ``rings`` cells (the caller searches those another way) or beyond ``bound``."""
    with PARALLEL:
        d2, row = nearest_rows(np.ascontiguousarray(Q, np.float64), *grid.args(), int(rings), float(bound) ** 2, 64)
    return d2, np.where(row >= 0, grid.order[np.maximum(row, 0)], -1)
