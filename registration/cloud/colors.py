"""Colour on a cloud: the intensity of RGB colours, and its gradient in each tangent plane (colored ICP's
target side, Park, Zhou, Koltun 2017)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def intensity(colors: NDArray) -> NDArray[np.float64]:
    return np.asarray(colors, dtype=np.float64)[:, :3].mean(axis=1)


def color_gradients(points: NDArray, normals: NDArray, gray: NDArray, tree, *, k: int = 20) -> NDArray[np.float64]:
    """Per point, the intensity gradient in its tangent plane (least squares over ``k`` neighbours,
    with d . n = 0 as one more equation weighed like the neighbours together)."""
    k = int(min(k, len(points)))
    _, nn = tree.query(points, k=k, workers=1 if len(points) < 50_000 else -1)
    Q = points[nn] - points[:, None, :]  # (N, k, 3)
    h = np.einsum("nkj,nj->nk", Q, normals)
    A = Q - h[..., None] * normals[:, None, :]  # neighbours projected on the tangent plane
    b = gray[nn] - gray[:, None]
    M = np.einsum("nki,nkj->nij", A, A) + k * np.einsum("ni,nj->nij", normals, normals)
    rhs = np.einsum("nki,nk->ni", A, b)
    M[:, np.arange(3), np.arange(3)] += 1e-12 * np.trace(M, axis1=1, axis2=2)[:, None] + 1e-300
    return np.linalg.solve(M, rhs[..., None])[..., 0]
