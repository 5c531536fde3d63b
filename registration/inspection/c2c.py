"""Cloud-to-cloud distances (CloudCompare's C2C): the exact distance of every compared point to its nearest
reference point, or, with a local model, to a least-squares plane or quadric through the reference's
neighbours of that point (the nearest-neighbour distance where the model is farther: a model can only take
the reference's sampling out of the distance, never add to it). Unsigned, as CloudCompare's."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

CHUNK = 1 << 19  # compared points modelled at a time (their neighbourhoods: CHUNK * k * 3 doubles)


def nearest_distances(tree, points: NDArray, max_distance: float | None = None) -> tuple[NDArray, NDArray]:
    """(distance, index of the nearest reference point) of each point; NaN and -1 beyond ``max_distance``."""
    d, i = tree.query(points, k=1, distance_upper_bound=np.inf if max_distance is None else max_distance)
    far = ~np.isfinite(d)
    d = np.where(far, np.nan, d)
    return d, np.where(far, -1, i)


def _plane_distance(Q: NDArray, q: NDArray) -> NDArray:
    """|distance| of q (M, 3) from the least-squares plane of its neighbours Q (M, k, 3)."""
    mu = Q.mean(axis=1)
    X = Q - mu[:, None]
    n = np.linalg.eigh(np.einsum("mki,mkj->mij", X, X))[1][:, :, 0]
    return np.abs(np.einsum("mi,mi->m", q - mu, n))


def _quadric_distance(Q: NDArray, q: NDArray) -> NDArray:
    """|height| of q over the least-squares quadric z = f(x, y) of its neighbours Q, in the frame of their
    plane (z along its normal), as CloudCompare's height function model."""
    mu = Q.mean(axis=1)
    X = Q - mu[:, None]
    frame = np.linalg.eigh(np.einsum("mki,mkj->mij", X, X))[1]  # columns: least to most spread
    L = np.einsum("mki,mij->mkj", X, frame)  # (x, y, z) = (most, middle, least spread)
    x, y, z = L[..., 2], L[..., 1], L[..., 0]
    A = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=-1)
    AtA = np.einsum("mki,mkj->mij", A, A) + 1e-12 * np.eye(6) * np.einsum("mki,mki->m", A, A)[:, None, None]
    coef = np.linalg.solve(AtA, np.einsum("mki,mk->mi", A, z)[..., None])[..., 0]
    p = np.einsum("mi,mij->mj", q - mu, frame)
    px, py, pz = p[:, 2], p[:, 1], p[:, 0]
    f = coef[:, 0] * px * px + coef[:, 1] * px * py + coef[:, 2] * py * py + coef[:, 3] * px + coef[:, 4] * py
    return np.abs(pz - (f + coef[:, 5]))


CELLS = (8.0, 64.0, 512.0)  # grid cells in reference spacings, finest first: a point far from the reference
# (a part of the compared epoch the reference never saw) is found by a coarser grid, not a tree of every point


def grid_distances(reference: NDArray, compared: NDArray, spacing: float, max_distance: float | None):
    """Exact nearest-neighbour distances on hashed grids (:func:`..kernels.cells.nearest`: up to three rings of
    cells about each point, cells farther than the best so far skipped), cells of 8, then 64 and 512 reference
    spacings for the points not found yet, then a KD-tree for any left; the compared points queried in the
    grid's cell order for memory locality (docs/benchmarks.md: 0.4x CloudCompare's time at 1 M and 10 M
    points). None where no grid can be made (a spacing far too small for the extent)."""
    from scanqc.registration.kernels.cells import CellGrid, in_grid_order, nearest

    bound = np.inf if max_distance is None else max_distance
    d = np.full(len(compared), np.inf)
    rest = np.arange(len(compared))
    for k, f in enumerate(CELLS):
        try:
            grid = CellGrid(reference, f * spacing)
        except ValueError:
            if k == 0:
                return None
            break
        order, Q = in_grid_order(grid, compared[rest])
        d2, _ = nearest(grid, Q, rings=3, bound=bound)
        d[rest[order]] = np.sqrt(d2)
        rest = rest[~np.isfinite(d[rest])]
        if len(rest) == 0 or bound <= 3 * f * spacing:  # every point found, or none left within the bound
            break
    if len(rest) and bound > 3 * CELLS[-1] * spacing:
        from scanqc.registration.cloud.neighbors import Tree

        d[rest] = nearest_distances(Tree(reference), compared[rest], max_distance)[0]
    d[~np.isfinite(d)] = np.nan
    return d


def cloud_to_cloud(
    reference: NDArray,
    compared: NDArray,
    *,
    max_distance: float | None = None,
    local_model: str = "none",
    neighbours: int = 12,
    spacing: float | None = None,
    on_progress=None,
) -> NDArray[np.float64]:
    """(N,) distance of each compared point to the reference cloud (NaN beyond ``max_distance``); ``spacing``:
    the reference's point spacing when known (measured otherwise)."""
    from scanqc.registration.cloud.neighbors import Tree
    from scanqc.registration.cloud.preprocess import measure_spacing

    spacing = spacing if spacing else measure_spacing(reference)
    d = grid_distances(reference, compared, spacing, max_distance)
    tree = None
    if d is None:
        tree = Tree(reference)
        d = nearest_distances(tree, compared, max_distance)[0]
    if local_model == "none":
        return d
    tree = tree or Tree(reference)
    k = min(neighbours, len(reference))
    for s in range(0, len(compared), CHUNK):
        rows = s + np.flatnonzero(np.isfinite(d[s : s + CHUNK]) & (d[s : s + CHUNK] > 0))
        if len(rows) == 0:
            continue
        _, idx = tree.squared(compared[rows], k, exact=False)
        Q = reference[np.clip(idx, 0, len(reference) - 1)]
        model = _plane_distance if local_model == "plane" else _quadric_distance
        with np.errstate(invalid="ignore"):
            m = model(Q, compared[rows])
        d[rows] = np.where(np.isfinite(m), np.minimum(d[rows], m), d[rows])
        if on_progress is not None:
            on_progress(min(1.0, (s + CHUNK) / len(compared)))
    return d
