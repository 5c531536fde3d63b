"""A uniform grid over points, hashed (compiled, numba): the points sorted by cell and the occupied cells in an
open-addressing table (MurmurHash3's finaliser, linear probing), so memory follows the points, not their box. M3C2's
neighbourhoods (:mod:`.cylinder`) and the exact nearest neighbour (:func:`nearest`) search it.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped, launch
from scanqc.registration.kernels.cellsort import _sort
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)

BITS = 21  # bits of a cell index per axis in a cell's key


def _bits(n: int) -> int:
    """The table's first size (doubled as it fills): room for a cell of every eight points."""
    return max(4, int(np.log2(n / 8 + 16)))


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
    """A key's home slot: MurmurHash3's 64-bit finaliser, so every bit of the three packed cell indices moves
    the low bits the mask keeps (a Fibonacci product's middle bits ignored the x index: keys of one (y, z)
    column shared a home and probed runs as long as the column)."""
    x = np.uint64(key)
    x ^= x >> np.uint64(33)
    x *= np.uint64(0xFF51AFD7ED558CCD)
    x ^= x >> np.uint64(33)
    x *= np.uint64(0xC4CEB9FE1A85EC53)
    x ^= x >> np.uint64(33)
    return np.int64(x & np.uint64(mask))


@nb.njit(cache=True)
def _bounds(P, a, b, out, ch):
    """Rows a..b's lowest and highest corner and whether all are finite, into out[ch] (lo, hi, bad)."""
    lx, ly, lz, hx, hy, hz = np.inf, np.inf, np.inf, -np.inf, -np.inf, -np.inf
    ok = True
    for i in range(a, b):
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            ok = False
        lx, ly, lz = min(lx, x), min(ly, y), min(lz, z)
        hx, hy, hz = max(hx, x), max(hy, y), max(hz, z)
    out[ch, 0], out[ch, 1], out[ch, 2], out[ch, 3], out[ch, 4], out[ch, 5] = lx, ly, lz, hx, hy, hz
    out[ch, 6] = 0.0 if ok else 1.0


@nb.njit(parallel=True, cache=True, nogil=True)
def _extent(P, nchunks):
    """(lowest, highest corner, every coordinate finite) in one pass over the rows (numpy's min(axis=0) of a
    narrow array took 0.24 s at 10 M points). Each thread's chunk is a call of its own: written inline in the
    parallel loop, numba's lowering made it 30 times slower than a serial pass (1.6 against 0.03 ms at 40,000)."""
    n = P.shape[0]
    step = (n + nchunks - 1) // nchunks
    out = np.empty((nchunks, 7))
    for ch in nb.prange(nchunks):
        _bounds(P, ch * step, min(n, (ch + 1) * step), out, ch)
    out_lo, out_hi = np.empty(3), np.empty(3)
    for k in range(3):
        out_lo[k], out_hi[k] = out[:, k].min(), out[:, 3 + k].max()
    return out_lo, out_hi, not (out[:, 6] > 0).any()


@nb.njit(parallel=True, cache=True, nogil=True)
def _cell_of(P, lo, h, dims, nchunks, eighth):
    """Each point's cell as its packed key (x, y, z indices in 21 bits each) and, where ``eighth`` has a row a
    point, the point's eighth of its cell into it (x, y, z halves as bits 2, 1, 0; the last cell's far face,
    where the index is clipped, in its upper half): from the same quotients, in the same pass."""
    n = P.shape[0]
    cell = np.empty(n, np.int64)
    step = (n + nchunks - 1) // nchunks
    halves = eighth.shape[0] == n
    for ch in nb.prange(nchunks):
        for i in range(ch * step, min(n, (ch + 1) * step)):
            u0, u1, u2 = (P[i, 0] - lo[0]) / h, (P[i, 1] - lo[1]) / h, (P[i, 2] - lo[2]) / h
            c0 = min(int(np.floor(u0)), dims[0] - 1)
            c1 = min(int(np.floor(u1)), dims[1] - 1)
            c2 = min(int(np.floor(u2)), dims[2] - 1)
            cell[i] = (c0 << 42) | (c1 << 21) | c2
            if halves:
                o0 = min(1, max(0, int(np.floor(2.0 * u0)) - 2 * c0))
                o1 = min(1, max(0, int(np.floor(2.0 * u1)) - 2 * c1))
                o2 = min(1, max(0, int(np.floor(2.0 * u2)) - 2 * c2))
                eighth[i] = 4 * o0 + 2 * o1 + o2
    return cell


@nb.njit(cache=True)
def _put(key, keys, mask):
    s = _home(key, mask)
    while keys[s] != -1 and keys[s] != key:
        s = (s + 1) & mask
    return s


@nb.njit(cache=True)
def _grow(keys, bits):
    """The table rehashed at ``bits``, and each old slot's new slot."""
    mask = (1 << bits) - 1
    new = np.full(1 << bits, -1, np.int64)
    remap = np.full(keys.shape[0], -1, np.int64)
    for s in range(keys.shape[0]):
        if keys[s] != -1:
            t = _put(keys[s], new, mask)
            new[t] = keys[s]
            remap[s] = t
    return new, remap


@nb.njit(cache=True, nogil=True)
def _insert_all(cell, bits):
    """The table of the distinct keys of ``cell`` (rehashed, the slots given so far remapped, whenever half
    full), each row's slot written over its key (no second array of N)."""
    mask = (1 << bits) - 1
    keys = np.full(1 << bits, -1, np.int64)
    i, used = _fill(cell, 0, keys, mask, 0)
    while i < cell.shape[0]:
        bits += 1
        mask = (1 << bits) - 1
        keys, remap = _grow(keys, bits)
        for j in range(i):
            cell[j] = remap[cell[j]]
        i, used = _fill(cell, i, keys, mask, used)
    return keys, cell, bits


@nb.njit(cache=True, nogil=True)
def _fill(cell, start, keys, mask, used):
    """Rows from ``start`` put in the table, each key written over by its slot, until one more cell would fill
    it over half: (the row stopped at, cells in the table). A row in its predecessor's cell (a scan's order)
    takes its slot unprobed. (The table's growth is kept out of this loop: a table reassigned inside it slowed
    every put some twentyfold.)"""
    prev, at = -1, -1
    for i in range(start, cell.shape[0]):
        key = cell[i]
        if key == prev:
            cell[i] = at
            continue
        s = _put(key, keys, mask)
        if keys[s] == -1:
            if 2 * (used + 1) > keys.shape[0]:
                return i, used
            keys[s] = key
            used += 1
        prev, at = key, s
        cell[i] = s
    return cell.shape[0], used


@nb.njit(parallel=True, cache=True, nogil=True)
def _numbering(keys, ordered, mask):
    """Each slot's cell number: the rank of its key among the occupied cells' keys (``ordered``, ascending),
    -1 where the slot is empty."""
    number = np.full(keys.shape[0], -1, np.int64)
    for r in nb.prange(ordered.shape[0]):
        number[_slot(ordered[r], keys, mask)] = r
    return number


@nb.njit(parallel=True, cache=True, nogil=True)
def _by_slot(number, first, count):
    """Cell numbers' (first, count) indexed by slot, as the searches look cells up (0 where empty)."""
    f, c = np.zeros(number.shape[0], np.int64), np.zeros(number.shape[0], np.int64)
    for s in nb.prange(number.shape[0]):
        r = number[s]
        if r >= 0:
            f[s], c[s] = first[r], count[r]
    return f, c


@nb.njit(parallel=True, cache=True, nogil=True)
def _by_slot_octants(number, first8, count8):
    """As :func:`_by_slot` from the octants' (first, count), and each slot's nine octant bounds (octant k's rows
    from octs[s, k] to octs[s, k + 1])."""
    m = number.shape[0]
    f, c, octs = np.zeros(m, np.int64), np.zeros(m, np.int64), np.zeros((m, 9), np.int64)
    for s in nb.prange(m):
        r = number[s]
        if r >= 0:
            f[s] = first8[8 * r]
            for k in range(8):
                octs[s, k] = first8[8 * r + k]
            octs[s, 8] = first8[8 * r + 7] + count8[8 * r + 7]
            c[s] = octs[s, 8] - f[s]
    return f, c, octs


@nb.njit(parallel=True, cache=True, nogil=True)
def _gather(index, values, eighth, nchunks):
    """values[index], written over ``index``, split over the threads; with an ``eighth`` a row, 8 values[index]
    plus it (the row's octant's number)."""
    n = index.shape[0]
    step = (n + nchunks - 1) // nchunks
    halves = eighth.shape[0] == n
    for ch in nb.prange(nchunks):
        for i in range(ch * step, min(n, (ch + 1) * step)):
            index[i] = 8 * values[index[i]] + eighth[i] if halves else values[index[i]]
    return index


class CellGrid:
    """Points sorted into cubes of side ``h`` and the occupied cubes hashed (see the module's text). The cells
    are laid out in their (x, y, z) order, so that neighbouring cells' points and a spatially ordered query's
    lookups stay in cache; the points are put in them by one counting sort in two cache-friendly passes, split
    over the threads (O(N); an argsort of the cells' keys took 2.5 times as long at 1 M). With ``octants``, each
    cell's points are also sorted by the cell's eighths and ``octs`` bounds them, so a search can skip the
    eighths it cannot meet (M3C2's cylinders and balls, whose cells hold a hundred points or more)."""

    octs: np.ndarray | None = None

    def __init__(self, points: np.ndarray, h: float, *, octants: bool = False) -> None:
        P = np.ascontiguousarray(points, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not (np.isfinite(h) and h > 0):
            raise ValueError("a cell grid takes finite (N, 3) points and a positive cell size")
        threads = nb.get_num_threads()
        with launch(len(P)):
            lo, hi, finite = _extent(P, threads)
        if not finite:
            raise ValueError("a cell grid takes finite (N, 3) points and a positive cell size")
        self.lo, self.h = lo, float(h)
        cells = np.floor((hi - lo) / h) + 1  # (tested as floats: a count past int64 would wrap to negative)
        if not np.all(cells < 1 << BITS):
            raise ValueError(f"the cell size {h:g} is too small for the points' extent (over {1 << BITS} cells)")
        self.dims = cells.astype(np.int64)
        with launch(len(P)):
            eighth = np.empty(len(P) if octants else 0, np.uint8)
            keys, slot, bits = _insert_all(_cell_of(P, lo, self.h, self.dims, threads, eighth), _bits(len(P)))
            mask = (1 << bits) - 1
            ordered = np.sort(keys[keys >= 0])  # the cells in (x, y, z) order
            number = _numbering(keys, ordered, mask)
            cid, ncells = _gather(slot, number, eighth, threads), len(ordered) * (8 if octants else 1)
            del eighth
            first, count, self.order, self.points = _sort(P, cid, ncells, threads)
            if octants:
                self.first, self.count, self.octs = _by_slot_octants(number, first, count)
            else:
                self.first, self.count = _by_slot(number, first, count)
        self.keys, self.mask = keys, mask

    def args(self) -> tuple:
        return self.points, self.lo, self.h, self.dims, self.keys, self.first, self.count, self.mask


@nb.njit(parallel=True, cache=True)
def _numbers_of(Q, lo, h, dims, keys, mask, number, nchunks):
    """The grid's cell number of each query's cell; one past the last where the grid has no such cell."""
    m = Q.shape[0]
    out = np.empty(m, np.int64)
    missing = 0
    for s in range(number.shape[0]):
        missing = max(missing, number[s] + 1)
    step = (m + nchunks - 1) // nchunks
    for ch in nb.prange(nchunks):
        for i in range(ch * step, min(m, (ch + 1) * step)):
            c0 = int(np.floor((Q[i, 0] - lo[0]) / h))
            c1 = int(np.floor((Q[i, 1] - lo[1]) / h))
            c2 = int(np.floor((Q[i, 2] - lo[2]) / h))
            out[i] = missing
            if 0 <= c0 < dims[0] and 0 <= c1 < dims[1] and 0 <= c2 < dims[2]:
                sl = _slot((c0 << 42) | (c1 << 21) | c2, keys, mask)
                if sl >= 0:
                    out[i] = number[sl]
    return out


def in_grid_order(grid: CellGrid, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order, Q[order]): the queries sorted by the grid's cells they fall in (those in none last), so a search
    of the grid visits its memory in runs. Read-only lookups in the grid's table, split over the threads: cheaper
    than a grid of the queries' own (whose table is filled one point at a time)."""
    order, S, _ = _by_grid_cells(grid, Q)
    return order, S


def sorted_into(grid: CellGrid, Q: np.ndarray) -> tuple[np.ndarray, CellGrid | None]:
    """(order, a grid of the queries): as :func:`in_grid_order`, and, where every query falls in a cell the
    grid has, the queries' own :class:`CellGrid` on the grid's table (no table of their own filled; the core
    points' spacing of an M3C2 comparison: 0.7 ms at the bunny's 10,000); None where some fall in none."""
    order, S, (first, count, number) = _by_grid_cells(grid, Q)
    if count[-1] > 0:
        return order, None
    own = CellGrid.__new__(CellGrid)
    own.lo, own.h, own.dims, own.keys, own.mask = grid.lo, grid.h, grid.dims, grid.keys, grid.mask
    own.first, own.count = _by_slot(number, first, count)
    own.order, own.points = order, S
    return order, own


def _by_grid_cells(grid: CellGrid, Q: np.ndarray):
    """(order, Q[order], (first, count of each cell number and one past for none, each slot's number))."""
    Q = np.ascontiguousarray(Q, np.float64)
    threads = nb.get_num_threads()
    with launch(len(Q)):
        ordered = np.sort(grid.keys[grid.keys >= 0])
        number = _numbering(grid.keys, ordered, grid.mask)
        cid = _numbers_of(Q, grid.lo, grid.h, grid.dims, grid.keys, grid.mask, number, threads)
        first, count, order, S = _sort(Q, cid, len(ordered) + 1, threads)
    return order, S, (first, count, number)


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
def _nearest_one(qx, qy, qz, S, lo, h, dims, keys, first, count, mask, rings, bound2, order, skip):
    """(squared distance, row) of the nearest point of S to q, searching rings of cells about q's cell outward
    and stopping once no cell left can hold a nearer point; (inf, -1) when none is found within ``rings`` rings
    (the caller's fallback) or within sqrt(bound2). ``skip`` >= 0: the rows j with order[j] == skip are passed
    over (a point's nearest other point, the point being one of the grid's)."""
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
                        if d2 < best and (skip < 0 or order[j] != skip):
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
    for ch in nb.prange(nchunks):  # (queries of their own: no row skipped, ``first`` standing in for an order)
        for i in range(ch * step, min(M, (ch + 1) * step)):
            d2[i], row[i] = _nearest_one(
                Q[i, 0], Q[i, 1], Q[i, 2], S, lo, h, dims, keys, first, count, mask, rings, bound2, first, -1
            )
    return d2, row


def nearest(grid: CellGrid, Q: np.ndarray, *, rings: int = 3, bound: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """(squared distance, index into the grid's input points) of each query's exact nearest point, or (inf, -1)
    where it lies beyond ``rings`` cells (the caller searches those another way) or beyond ``bound``."""
    with PARALLEL:
        d2, row = nearest_rows(np.ascontiguousarray(Q, np.float64), *grid.args(), int(rings), float(bound) ** 2, 64)
    return d2, np.where(row >= 0, grid.order[np.maximum(row, 0)], -1)
