"""Nearest-neighbour queries: the KD-tree every stage shares (:class:`Tree`), its bounded queries' occupancy
grid, and :func:`nearest`. One resolution of a cloud (points, tree, normals) is :mod:`.level`."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import NDArray


def bounds(points: NDArray) -> tuple[NDArray, NDArray]:
    """(lowest, highest) coordinate of (N, d) points, column by column: numpy's ``min(axis=0)`` on a narrow
    array is 18 times slower (1.6 against 0.09 ms on 40,000 points); the same values (NaN where a column has one)."""
    P = np.asarray(points)
    if P.ndim != 2 or len(P) == 0:
        return P.min(axis=0), P.max(axis=0)
    return np.array([P[:, c].min() for c in range(P.shape[1])]), np.array([P[:, c].max() for c in range(P.shape[1])])


def threads_for(n: int) -> int:
    """Threads for a build or a query of ``n`` points: one under 1,000 (threads cost more than they save
    there), else every core this process may use."""
    if n < 1000:
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity call on this platform
        return max(1, os.cpu_count() or 1)


class Tree:
    """A KD-tree over (N, 3) points answering ``query`` as scipy's ``cKDTree.query`` does (distances
    ascending, inf and index N beyond ``distance_upper_bound`` or past the last point; (M,) arrays for
    k = 1, (M, k) otherwise), on small_gicp's KD-tree (exact, float64, built and queried on every core
    for all but small inputs): the alignment path then never imports SciPy, and it builds and queries faster
    than Open3D's search, which it replaced, with the same neighbours (docs/benchmarks.md). Any other cKDTree method
    or attribute is served by a cKDTree built on first use."""

    def __init__(self, points: NDArray) -> None:
        self.data = np.ascontiguousarray(points, dtype=np.float64)
        self.n = len(self.data)
        self._sg = None
        self._scipy = None
        self._grids: dict = {}  # bound -> [Occupancy, queries left to skip it]

    def query(self, x, k: int = 1, distance_upper_bound: float = np.inf, workers: int = 1, **kw):
        if kw or not isinstance(k, (int, np.integer)) or np.ndim(x) != 2:
            return self._kd().query(x, k=k, distance_upper_bound=distance_upper_bound, workers=workers, **kw)
        q = np.ascontiguousarray(x, dtype=np.float64)
        k = int(k)
        d = np.full((len(q), k), np.inf)
        i = np.full((len(q), k), self.n, dtype=np.intp)
        m = min(k, self.n)
        if len(q) and m:
            rows = self._near(q, float(distance_upper_bound))
            d2, idx = self.squared(q if rows is None else q[rows], m)
            lost = (idx < 0) | (idx >= self.n)  # not found (a query of NaN): as beyond the bound
            sel = slice(None) if rows is None else rows
            d[sel, :m], i[sel, :m] = np.sqrt(d2), np.where(lost, self.n, idx)
            far = ~(d < distance_upper_bound) | (i >= self.n)  # cKDTree's bound is strict; a NaN query finds nothing
            d[far], i[far] = np.inf, self.n
        return (d[:, 0], i[:, 0]) if k == 1 else (d, i)

    def _near(self, q: NDArray, bound: float) -> NDArray | None:
        """Rows of ``q`` that may have a point within ``bound`` (None: all of them). A search far from every
        point is the KD-tree's slowest (15 against 0.9 ms for 5,000 queries on a bunny level), and a bounded
        query answers those rows with inf anyway; the grid of :class:`Occupancy` finds them first. Where it
        finds almost none (an ICP level near convergence), the next three queries at that bound skip it."""
        if not (np.isfinite(bound) and bound > 0) or len(q) < 256 or self.n < 32:
            return None
        state = self._grids.get(bound)
        if state is None:
            if len(self._grids) > 8:
                self._grids.clear()
            try:
                grid = Occupancy(self.data, bound)
            except ValueError:  # points that span no finite box: every query searched
                grid = None
            state = self._grids[bound] = [grid, 0]
        if state[0] is None:
            return None
        if state[1] > 0:
            state[1] -= 1
            return None
        rows = np.flatnonzero(state[0].near(q))
        if len(rows) > 0.97 * len(q):
            state[1] = 3
        return rows

    def squared(self, x: NDArray, k: int, *, exact: bool = True) -> tuple[NDArray, NDArray]:
        """(squared distances, indices), each (M, k), of the ``k`` nearest points (k at most the tree's size),
        unbounded. The distances are summed as dx^2 + dy^2 + dz^2, in that order, as SciPy's and Open3D's trees
        and our compiled sweep (scanqc.registration.kernels.spacing) do: small_gicp's own, summed in another order,
        can differ
        in the last bit, and a spacing or a filter's threshold would then depend on the path it took. With
        ``exact=False``, small_gicp's own (a third of the time for many neighbours: weights need no last bit)."""
        if not 1 <= k <= self.n:
            raise ValueError(f"k must be in [1, {self.n}], got {k}")
        q = np.ascontiguousarray(x, dtype=np.float64)
        idx, d2 = self.small_gicp().batch_knn_search(q, int(k), num_threads=threads_for(len(q)))
        idx = np.asarray(idx, dtype=np.intp)
        if not exact:
            return np.where((idx >= 0) & (idx < self.n), np.asarray(d2), np.inf), idx
        found = (idx >= 0) & (idx < self.n)
        nb = self.data[np.where(found, idx, 0)]  # (M, k, 3)
        dx, dy, dz = (nb[..., c] - q[:, None, c] for c in range(3))
        exact = dx * dx + dy * dy + dz * dz
        return np.where(found, exact, np.asarray(d2)), idx

    def nearest_squared(self, x: NDArray) -> NDArray[np.float64]:
        """(M,) squared distance of each query to its nearest point, as small_gicp sums it (no index, no
        bound, no recomputation: the cheapest count of a moved cloud's inliers; inf for a query of NaN)."""
        q = np.ascontiguousarray(x, dtype=np.float64)
        if len(q) == 0 or self.n == 0:
            return np.full(len(q), np.inf)
        idx, d2 = self.small_gicp().batch_knn_search(q, 1, num_threads=threads_for(len(q)))
        idx, d2 = np.asarray(idx).reshape(-1), np.asarray(d2, dtype=np.float64).reshape(-1)
        return np.where((idx < self.n) & (d2 == d2), d2, np.inf)  # (NaN != NaN)

    def small_gicp(self):
        """The small_gicp KdTree behind the queries (built on first use), for small_gicp's own calls on these points."""
        if self._sg is None:
            import small_gicp

            self._sg = small_gicp.KdTree(self.data, num_threads=threads_for(self.n))
        return self._sg

    def _kd(self):
        if self._scipy is None:
            from scipy.spatial import cKDTree

            self._scipy = cKDTree(self.data)
        return self._scipy

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._kd(), name)


class Occupancy:
    """The cells of a grid over some points that hold one, grown by a cell: a point outside them has no point
    within ``bound`` (cells are at least ``bound`` wide, so such a point's own cell or a neighbour holds it).
    At most 32 cells a point (and between 65,536 and two million): a wide, sparse cloud gets wider cells, which
    stay exact (a LiDAR level of 9,053 points: 2.3 ms to build with 1.2 M cells, 1.1 ms with 0.18 M)."""

    def __init__(self, points: NDArray, bound: float, most: int | None = None) -> None:
        most = most or min(2_000_000, max(1 << 16, 32 * len(points)))
        self.lo, hi = bounds(points)
        ext = hi - self.lo
        if not (np.all(np.isfinite(ext)) and np.isfinite(bound) and bound > 0):
            raise ValueError("an occupancy grid needs finite points and a finite, positive bound")
        # cells a millionth wider than the bound: rounding in a cell index (under 1e-9 of a cell at two million
        # cells an axis) never puts two points closer than the bound two cells apart
        h = bound * (1.0 + 1e-6)
        while np.prod(np.floor(ext / h) + 3) > most:
            h *= 1.25
        self.h = h
        shape = np.floor(ext / h).astype(np.int64) + 3  # a cell of margin on each side
        grid = np.zeros(shape, dtype=bool)
        c = self._cells(points)
        grid[c[:, 0], c[:, 1], c[:, 2]] = True
        for ax in range(3):  # grow by one cell along each axis in turn: the 27-neighbourhood
            g = grid.copy()
            lo, hi = [slice(None)] * 3, [slice(None)] * 3
            lo[ax], hi[ax] = slice(0, -1), slice(1, None)
            g[tuple(lo)] |= grid[tuple(hi)]
            g[tuple(hi)] |= grid[tuple(lo)]
            grid = g
        self.grid = grid

    def _cells(self, x: NDArray) -> NDArray[np.int64]:
        with np.errstate(invalid="ignore"):
            return np.floor((x - self.lo) / self.h).astype(np.int64) + 1

    def near(self, q: NDArray) -> NDArray[np.bool_]:
        """Whether each query may have a point within the bound (False: it has none). Cheap rather than sharp:
        a query off the grid is clamped to its margin, and one a fraction of a cell below it truncates into it;
        either can only say "may" of a far query, never "none" of a near one."""
        shape = np.asarray(self.grid.shape)
        with np.errstate(invalid="ignore"):
            c = ((q - self.lo) * (1.0 / self.h) + 1.0).astype(np.int64)
        np.clip(c, 0, shape - 1, out=c)
        flat = c @ np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
        return self.grid.reshape(-1)[flat]


def nearest(tree, queries: NDArray, dist: float = np.inf, k: int = 1):
    """k-nearest query on a :class:`Tree` or a scipy cKDTree: distances are inf (index n) beyond ``dist``. A Tree
    picks its own threads (:func:`threads_for`); a cKDTree gets one worker under 50,000 queries (its
    threads only pay off on large queries)."""
    return tree.query(queries, k=k, distance_upper_bound=dist, workers=1 if len(queries) < 50_000 else -1)
