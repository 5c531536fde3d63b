"""Local shape descriptors for global alignment: Fast Point Feature Histograms (Rusu, Blodow, Beetz 2009) as
Open3D computes them, so that the alignment path never loads Open3D (0.25-0.40 s of every ``scanqc align``).
Three paths, the same histograms: the C kernel with its own grid search for the neighbourhoods (the usual one),
the C kernel on our KD-tree's neighbours (where that grid would not fit), and numpy on the KD-tree's neighbours
(where the kernel is not built: scanqc.registration.kernels.native)."""

from __future__ import annotations

import ctypes

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.neighbors import Tree
from scanqc.registration.kernels.native import kernel

BINS = 11  # per angle: 3 x 11 = 33 values a point


def fpfh(
    points: NDArray, normals: NDArray, radius: float, *, max_nn: int = 100, tree: Tree | None = None
) -> NDArray[np.float64]:
    """(N, 33) FPFH of each point over its hybrid neighbourhood (the ``max_nn`` nearest, those strictly within
    ``radius``), Open3D's definition (``compute_fpfh_feature``) step for step:

    - the SPFH of a point: the 3 angles (alpha, phi, theta) of its Darboux frame to each neighbour but the first
      (itself), 11 bins each, every pair adding 100 / (neighbours - 1), so each third sums to 100;
    - its FPFH: the neighbours' SPFH weighted by one over their squared distance, each third scaled back to sum
      to 100, plus its own SPFH. A point with no neighbour but itself gets zeros.

    The same histograms as Open3D's to rounding (tests/test_features.py); ``tree``: the points' tree, if built."""
    P = np.ascontiguousarray(points, dtype=np.float64)
    Nn = np.ascontiguousarray(normals, dtype=np.float64)
    n = len(P)
    if n == 0:
        return np.zeros((0, 3 * BINS))
    k = min(int(max_nn), n)
    lib = kernel("fpfh")
    if lib is not None:
        out = _compiled_ball(lib, P, Nn, float(radius), k)
        if out is not None:
            return out
    d2, idx = (tree if tree is not None else Tree(P)).squared(P, k, exact=lib is None)
    if lib is not None:  # (which sums the squared distances itself, as the tree's exact ones)
        return _compiled(lib, P, Nn, idx, float(radius) ** 2)
    within = d2 < float(radius) ** 2  # ascending rows: a prefix of each
    count = within.sum(axis=1)
    spfh = _spfh(P, Nn, idx, within, count)
    return _weighted(spfh, d2, idx, within, count)


def _spfh(P: NDArray, Nn: NDArray, idx: NDArray, within: NDArray, count: NDArray) -> NDArray[np.float64]:
    pair = within.copy()
    pair[:, 0] = False  # the first neighbour is the point itself
    rows, cols = np.nonzero(pair)
    j = idx[rows, cols]
    PT, NT = P.T.copy(), Nn.T.copy()  # components as rows: gathers and products on 1-D arrays
    bins = _pair_bins(PT[:, rows], NT[:, rows], PT[:, j], NT[:, j])  # (3, pairs) in [0, 11)
    incr = 100.0 / np.maximum(count - 1, 1)
    base = rows * (3 * BINS)
    out = np.zeros(len(P) * 3 * BINS)
    for g in range(3):
        out += np.bincount(base + (g * BINS) + bins[g], weights=incr[rows], minlength=len(out))
    return out.reshape(len(P), 3 * BINS)


def _pair_bins(p1: NDArray, n1: NDArray, p2: NDArray, n2: NDArray) -> NDArray[np.int64]:
    """The bins (3, pairs) of Open3D's pair features (alpha, phi, theta) of each pair, given as (3, pairs)
    components: the source side is the one whose normal makes the smaller angle with the line between
    them; a pair at one place, or along a normal, has all three zero (the middle bins)."""
    d = p2 - p1
    dist = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    safe = np.where(dist > 0, dist, 1.0)
    a1 = (n1[0] * d[0] + n1[1] * d[1] + n1[2] * d[2]) / safe
    a2 = (n2[0] * d[0] + n2[1] * d[1] + n2[2] * d[2]) / safe
    swap = np.abs(a1) < np.abs(a2)
    u = np.where(swap, n2, n1)  # the frame's first axis
    m = np.where(swap, n1, n2)  # the other normal
    d = np.where(swap, -d, d)
    theta = np.where(swap, -a2, a1)
    v = np.stack([d[1] * u[2] - d[2] * u[1], d[2] * u[0] - d[0] * u[2], d[0] * u[1] - d[1] * u[0]])
    vn = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    v /= np.where(vn > 0, vn, 1.0)
    w = np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])
    phi = v[0] * m[0] + v[1] * m[1] + v[2] * m[2]
    alpha = np.arctan2(w[0] * m[0] + w[1] * m[1] + w[2] * m[2], u[0] * m[0] + u[1] * m[1] + u[2] * m[2])
    zero = (dist == 0) | (vn == 0)
    # (each in the kernel's order of operations: a bin's edge falls on the same side)
    F = np.stack([BINS * (alpha + np.pi) / (2.0 * np.pi), BINS * (phi + 1.0) * 0.5, BINS * (theta + 1.0) * 0.5])
    F[:, zero] = BINS * 0.5  # the features (0, 0, 0)
    return np.clip(np.floor(F), 0, BINS - 1).astype(np.int64)


def _weighted(spfh: NDArray, d2: NDArray, idx: NDArray, within: NDArray, count: NDArray, block: int = 512) -> NDArray:
    """FPFH from the SPFH: the neighbours' (not the point itself, nor any at distance 0) over their squared
    distance, each third rescaled to 100, plus the point's own; zeros where a point has no neighbour."""
    n = len(spfh)
    out = np.zeros_like(spfh)
    use = within.copy()
    use[:, 0] = False
    use &= d2 > 0
    w = np.where(use, 1.0 / np.where(d2 > 0, d2, 1.0), 0.0)
    for s in range(0, n, block):
        e = min(s + block, n)
        acc = np.einsum("ik,ikj->ij", w[s:e], spfh[idx[s:e]])  # (rows, 33)
        sums = acc.reshape(-1, 3, BINS).sum(axis=2)
        scale = np.where(sums != 0, 100.0 / np.where(sums != 0, sums, 1.0), 0.0)
        acc = (acc.reshape(-1, 3, BINS) * scale[:, :, None]).reshape(-1, 3 * BINS)
        out[s:e] = acc + spfh[s:e]
    out[count <= 1] = 0.0
    return out


def _compiled(lib, P: NDArray, Nn: NDArray, idx: NDArray, r2: float) -> NDArray[np.float64]:
    """The same in C (registration/kernels/native/fpfh.c), which also sums each neighbour's squared distance as
    dx^2 + dy^2 + dz^2 (Open3D's tree's order) before the radius test."""
    n, k = idx.shape
    I = np.ascontiguousarray(idx, dtype=np.int64)
    spfh, out = np.empty((n, 3 * BINS)), np.empty((n, 3 * BINS))
    count, d2 = np.empty(n, dtype=np.int64), np.empty((n, k))
    ptr = ctypes.c_void_p
    lib.scanqc_fpfh(
        ctypes.c_int64(n),
        ctypes.c_int64(k),
        ptr(P.ctypes.data),
        ptr(Nn.ctypes.data),
        ptr(I.ctypes.data),
        ctypes.c_double(r2),
        ptr(spfh.ctypes.data),
        ptr(out.ctypes.data),
        ptr(count.ctypes.data),
        ptr(d2.ctypes.data),
    )
    return out


def _compiled_ball(lib, P: NDArray, Nn: NDArray, radius: float, k: int) -> NDArray[np.float64] | None:
    """The same in C with its own search for the neighbourhoods: a grid of cells ``radius`` wide, every point
    strictly within the radius, the ``k`` nearest kept (a KD-tree's 100 nearest cost as much as the histograms).
    None where the grid would not fit (a cloud spanning 10^15 radii, or no memory): the tree's search then serves."""
    n = len(P)
    spfh, out = np.empty((n, 3 * BINS)), np.empty((n, 3 * BINS))
    count, idx, d2 = np.empty(n, dtype=np.int64), np.empty((n, k), dtype=np.int64), np.empty((n, k))
    ptr = ctypes.c_void_p
    failed = lib.scanqc_fpfh_ball(
        ctypes.c_int64(n),
        ptr(P.ctypes.data),
        ptr(Nn.ctypes.data),
        ctypes.c_double(radius),
        ctypes.c_int64(k),
        ptr(spfh.ctypes.data),
        ptr(out.ctypes.data),
        ptr(count.ctypes.data),
        ptr(idx.ctypes.data),
        ptr(d2.ctypes.data),
    )
    return None if failed else out
