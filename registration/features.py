"""Local shape descriptors for global alignment."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._o3d import cloud as _pc
from ._o3d import o3d


def fpfh(points: NDArray, normals: NDArray, radius: float, *, max_nn: int = 100) -> NDArray[np.float64]:
    """Fast Point Feature Histograms (Rusu et al. 2009, Open3D): (N, 33) float64."""
    m = o3d()
    f = m.pipelines.registration.compute_fpfh_feature(
        _pc(points, normals), m.geometry.KDTreeSearchParamHybrid(radius=float(radius), max_nn=max_nn)
    )
    return np.ascontiguousarray(np.asarray(f.data).T)


def to_o3d_feature(F: NDArray):
    f = o3d().pipelines.registration.Feature()
    f.data = np.ascontiguousarray(F.T, dtype=np.float64)
    return f
