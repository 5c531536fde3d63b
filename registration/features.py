"""Local shape descriptors for global alignment."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._o3d import o3d


def fpfh(points: NDArray, normals: NDArray, radius: float, *, max_nn: int = 100) -> NDArray[np.float64]:
    """Fast Point Feature Histograms (Rusu et al. 2009, Open3D): (N, 33) float64.

    Open3D's tensor implementation: the same histograms as its legacy ``compute_fpfh_feature`` to the last bit
    (checked in tests/test_ransac.py), in about two thirds of its time (17 against 25 ms on 2,088 points)."""
    m = o3d()
    pc = m.t.geometry.PointCloud(m.core.Tensor(np.ascontiguousarray(points, dtype=np.float64)))
    pc.point.normals = m.core.Tensor(np.ascontiguousarray(normals, dtype=np.float64))
    f = m.t.pipelines.registration.compute_fpfh_feature(pc, max_nn=int(max_nn), radius=float(radius))
    return np.ascontiguousarray(f.numpy(), dtype=np.float64)


def to_o3d_feature(F: NDArray):
    f = o3d().pipelines.registration.Feature()
    f.data = np.ascontiguousarray(F.T, dtype=np.float64)
    return f


MIN_MUTUAL = 9  # fewer mutual matches than this: every source point's nearest match serves (Open3D's rule, 3 x ransac_n)


def mutual_matches(F_src: NDArray, F_tgt: NDArray) -> NDArray[np.int32]:
    """(M, 2) int32 rows (source index, target index) of mutual nearest neighbours in feature space (Euclidean, the
    exact minimum; ties go to the lower index), in source order; when fewer than MIN_MUTUAL are mutual, every source
    point with its nearest target point. The set Open3D's ``registration_ransac_based_on_feature_matching`` builds
    with its mutual filter, computed once per voxel for every RANSAC run there, by products on one BLAS thread."""
    from ._blas import one_thread

    A = np.asarray(F_src, dtype=np.float64)
    B = np.asarray(F_tgt, dtype=np.float64)
    if len(A) == 0 or len(B) == 0:
        return np.empty((0, 2), dtype=np.int32)
    nb, na = np.einsum("ij,ij->i", B, B), np.einsum("ij,ij->i", A, A)
    j = np.empty(len(A), dtype=np.intp)  # each source row's nearest target row
    i, best = np.zeros(len(B), dtype=np.intp), np.full(len(B), np.inf)  # each target row's nearest source row
    with one_thread():
        for k in range(0, len(A), 128):  # blocks of rows: the (128, N) products stay in cache (2x faster than one product)
            G = A[k:k + 128] @ B.T
            G *= -2.0  # squared distances less a per-row (or per-column) constant: the argmin is the same
            j[k:k + 128] = np.argmin(G + nb[None, :], axis=1)
            D = G + na[k:k + 128, None]
            rows = np.argmin(D, axis=0)
            d = D[rows, np.arange(len(B))]
            closer = d < best  # strictly: an earlier block keeps a tie
            best[closer], i[closer] = d[closer], rows[closer] + k
    src = np.arange(len(A))
    mutual = np.flatnonzero(i[j] == src)
    keep = mutual if len(mutual) >= MIN_MUTUAL else src
    return np.stack([keep, j[keep]], axis=1).astype(np.int32)
