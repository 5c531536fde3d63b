"""Unit normals of a cloud from local PCA (a ball or the k nearest), oriented consistently: the
FPFH's ball normals (C kernel, numpy where it is not built) and small_gicp's k-nearest normals."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.neighbors import Tree, threads_for


def estimate_normals(
    points: NDArray,
    radius: float | None,
    *,
    max_nn: int = 30,
    viewpoint: NDArray | None = None,
    tree: Tree | None = None,
) -> NDArray[np.float64]:
    """Unit normals from local PCA, oriented consistently.

    With a ``radius`` the neighbourhood is the hybrid radius/``max_nn`` ball (what FPFH expects; Open3D's rule:
    the ``max_nn`` nearest, those strictly within the radius, at least 3 of them, else (0, 0, 1)); with
    ``radius=None`` it is the ``max_nn`` nearest neighbours, which stays a surface patch on anisotropic scans
    (LiDAR rings, scan lines) where a small ball holds a single line of points: those are small_gicp's normals
    (20 nearest on a 19,592-point bunny level against Open3D's: 1 - |cos| at most 3e-4, median 0). ``tree``: the
    points' tree (scanqc.registration.cloud.neighbors.Tree), built here when not given.

    With a ``viewpoint`` (the sensor origin, when known) every normal faces it. Without one each normal
    is turned to point away from the cloud's centroid: a rule that moves with the cloud, so the same scan
    gives the same features wherever it lies.
    """
    P = np.ascontiguousarray(points, dtype=np.float64)
    if len(P) < 3:
        N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    else:
        tree = tree if tree is not None else Tree(P)
        k = min(int(max_nn), len(P))
        N = _knn_normals(P, tree, k) if radius is None and k >= 5 else _ball_normals(P, tree, radius, k)
    if viewpoint is not None:
        away = np.einsum("ij,ij->i", N, np.asarray(viewpoint, dtype=np.float64) - P) < 0
    else:
        away = np.einsum("ij,ij->i", N, P - P.mean(0)) < 0
    return np.ascontiguousarray(np.where(away[:, None], -N, N))


def _ball_normals(P: NDArray, tree: Tree, radius: float | None, k: int) -> NDArray[np.float64]:
    """The direction of least variance of each point's neighbourhood: its ``k`` nearest, those strictly within
    ``radius`` (all ``k`` when None); (0, 0, 1) where fewer than 3 are (Open3D's rule)."""
    from scanqc.registration.kernels.native import kernel

    lib = kernel("normals")
    if lib is not None:  # the same in C (registration/kernels/native/normals.c)
        _, idx = tree.squared(P, k, exact=False)
        return _compiled_normals(lib, P, idx, -1.0 if radius is None else float(radius) ** 2)
    d2, idx = tree.squared(P, k)
    use = np.ones_like(d2, dtype=bool) if radius is None else d2 < float(radius) ** 2
    n = use.sum(axis=1)
    Q = P[idx] * use[..., None]
    mean = Q.sum(axis=1) / np.maximum(n, 1)[:, None]
    D = (P[idx] - mean[:, None, :]) * use[..., None]
    C = np.einsum("nki,nkj->nij", D, D)
    N = np.linalg.eigh(C)[1][:, :, 0]
    N[n < 3] = (0.0, 0.0, 1.0)
    return np.ascontiguousarray(N)


def _compiled_normals(lib, P: NDArray, idx: NDArray, r2: float) -> NDArray[np.float64]:
    import ctypes

    I = np.ascontiguousarray(idx, dtype=np.int64)
    N = np.empty((len(P), 3))
    ptr = ctypes.c_void_p
    lib.scanqc_normals(
        ctypes.c_int64(len(P)),
        ctypes.c_int64(I.shape[1]),
        ptr(P.ctypes.data),
        ptr(I.ctypes.data),
        ctypes.c_double(r2),
        ptr(N.ctypes.data),
    )
    return N


def _knn_normals(P: NDArray, tree: Tree, k: int) -> NDArray[np.float64]:
    """small_gicp's normals of the ``k`` nearest neighbours, found on ``tree`` (built on ``P``)."""
    import small_gicp

    pc = small_gicp.PointCloud(np.ascontiguousarray(P, dtype=np.float64))
    small_gicp.estimate_normals(pc, tree.small_gicp(), num_neighbors=int(k), num_threads=threads_for(len(P)))
    return np.array(pc.normals()[:, :3])
