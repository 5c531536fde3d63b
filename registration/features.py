"""Local shape descriptors for global alignment."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._o3d import o3d


def fpfh(points: NDArray, normals: NDArray, radius: float, *, max_nn: int = 100) -> NDArray[np.float64]:
    """Fast Point Feature Histograms (Rusu et al. 2009, Open3D): (N, 33) float64.

    Open3D's tensor implementation: the same histograms as its legacy ``compute_fpfh_feature`` to the last bit
    (checked in tests/test_features.py), in about two thirds of its time (17 against 25 ms on 2,088 points)."""
    m = o3d()
    pc = m.t.geometry.PointCloud(m.core.Tensor(np.ascontiguousarray(points, dtype=np.float64)))
    pc.point.normals = m.core.Tensor(np.ascontiguousarray(normals, dtype=np.float64))
    f = m.t.pipelines.registration.compute_fpfh_feature(pc, max_nn=int(max_nn), radius=float(radius))
    return np.ascontiguousarray(f.numpy(), dtype=np.float64)


def to_o3d_feature(F: NDArray):
    f = o3d().pipelines.registration.Feature()
    f.data = np.ascontiguousarray(F.T, dtype=np.float64)
    return f
