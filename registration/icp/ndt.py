"""The normal distributions transform (Biber and Strasser 2003; Magnusson 2009, point-to-distribution).

The target is summarised on a voxel grid: one Gaussian (mean, covariance) per cell holding enough
points, its covariance regularised so that no eigenvalue is under 1 % of the largest (a planar
cell stays a flat disc, not a singular one). A moved source point is scored against the Gaussian
whose mean is nearest (within the gate) by ``exp(-m / 2)``, ``m`` its squared Mahalanobis distance;
maximising the summed score is solved by iteratively reweighted Gauss-Newton on the Mahalanobis
residuals, the score's own derivative giving each point its weight (a point beyond ``m = 16``,
four sigmas, gets none). Suited to LiDAR-like data, where the cells' shapes carry more than the
sparse points do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.icp.core import solve_twist
from scanqc.registration.transforms import Transform, exp_se3

MIN_CELL_POINTS = 6
M_GATE = 16.0


@dataclass(frozen=True, eq=False)
class NdtGrid:
    """The target's Gaussians: means (M, 3), inverse covariances (M, 3, 3), a k-d tree of the means."""

    cell: float
    means: NDArray[np.float64]
    inv_cov: NDArray[np.float64]
    tree: object

    def __len__(self) -> int:
        return len(self.means)


def ndt_grid(points: NDArray, cell: float) -> NdtGrid:
    """One Gaussian per occupied ``cell``-sized voxel with at least MIN_CELL_POINTS points."""
    from scipy.spatial import cKDTree

    key = np.floor((points - points.min(0)) / cell).astype(np.int64)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    ok = counts[inv] >= MIN_CELL_POINTS
    inv, P = inv[ok], points[ok]
    _, inv = np.unique(inv, return_inverse=True)
    n = np.bincount(inv).astype(np.float64)
    if not len(n):
        return NdtGrid(cell, np.zeros((0, 3)), np.zeros((0, 3, 3)), cKDTree(np.zeros((1, 3))))
    mean = np.stack([np.bincount(inv, P[:, k]) for k in range(3)], axis=1) / n[:, None]
    D = P - mean[inv]
    cov = np.zeros((len(n), 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(inv, D[:, i] * D[:, j]) / (n - 1)
    w, V = np.linalg.eigh(cov)
    w = np.maximum(w, 0.01 * w[:, 2:3]) + 1e-12 * cell * cell
    inv_cov = np.einsum("nij,nj,nkj->nik", V, 1.0 / w, V)
    return NdtGrid(cell, mean, inv_cov, cKDTree(mean))


def ndt_step(grid: NdtGrid, X: NDArray, gate: float) -> tuple[Transform, int, float]:
    """One reweighted Gauss-Newton step for the moved source points ``X``: (dT, points scored,
    RMS distance to their Gaussians' means)."""
    d, j = grid.tree.query(X, k=1, distance_upper_bound=gate, workers=1 if len(X) < 50_000 else -1)
    ok = np.flatnonzero(np.isfinite(d))
    if len(ok) < 6:
        return np.eye(4), len(ok), float("inf")
    x, e, A = X[ok], X[ok] - grid.means[j[ok]], grid.inv_cov[j[ok]]
    Ae = np.einsum("nij,nj->ni", A, e)
    m = np.einsum("ni,ni->n", e, Ae)
    w = np.where(m < M_GATE, np.exp(-0.5 * m), 0.0)
    if not w.any():
        return np.eye(4), 0, float("inf")
    # e(xi) = exp(xi) x - mean: de/d(omega) = -[x]x, de/dv = I
    Jw = np.zeros((len(x), 3, 6))
    Jw[:, :, 3:] = np.eye(3)
    Jw[:, 0, 1], Jw[:, 0, 2] = x[:, 2], -x[:, 1]
    Jw[:, 1, 0], Jw[:, 1, 2] = -x[:, 2], x[:, 0]
    Jw[:, 2, 0], Jw[:, 2, 1] = x[:, 1], -x[:, 0]
    AJ = np.einsum("nij,njk->nik", A, Jw)
    H = np.einsum("n,nji,njk->ik", w, Jw, AJ)
    b = np.einsum("n,nji,nj->i", w, Jw, Ae)
    return exp_se3(solve_twist(H, b)), int(np.count_nonzero(w)), float(np.sqrt(np.mean(d[ok] ** 2)))
