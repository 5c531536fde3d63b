"""The one ICP core: correspondences, robust kernels, trimming and one Gauss-Newton step.

Every rigid fit in ScanQC is a loop over these pieces: pairwise point-to-plane and point-to-point
ICP (:mod:`.levels`), the inspection's fit against the CAD triangles
(:func:`scanqc.registration.inspection.fit.fit_to_surface`) and the joint multi-view refinement
(:mod:`scanqc.registration.multiview.refine`). A new objective plugs in here: a residual, its rows of the
Jacobian and a step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.neighbors import nearest
from scanqc.registration.errors import ParameterError
from scanqc.registration.transforms import Transform, apply, exp_se3, project_to_rotation

Kernel = Literal["none", "huber", "tukey"]
Objective = Literal["point_to_plane", "point_to_point"]


@dataclass(frozen=True, eq=False)
class Pairs:
    """Matched points: ``p`` moved source points, ``q`` their partners on the target, ``n`` the
    target normals there (None for point-to-point), ``d`` the point distances |p - q|, ``index``
    the row of each pair in the query array, ``target`` the partner's row in the target (when
    the partners are target points)."""

    p: NDArray[np.float64]
    q: NDArray[np.float64]
    n: NDArray[np.float64] | None
    d: NDArray[np.float64]
    index: NDArray[np.int64]
    target: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return len(self.p)

    def residuals(self, objective: Objective) -> NDArray[np.float64]:
        """Point-to-plane residuals n.(p - q), or the point distances."""
        if objective == "point_to_plane":
            return np.einsum("ij,ij->i", self.p - self.q, self.n)
        return self.d


def correspond(
    target: CloudLevel,
    moved: NDArray,
    gate: float,
    *,
    trim: float | None = None,
    with_normals: bool = True,
) -> Pairs:
    """Nearest target point of every moved source point within ``gate`` (KD-tree); with ``trim``
    only that fraction of the closest pairs is kept (trimmed ICP for partial overlap)."""
    d, j = nearest(target.tree, moved, gate)
    ok = np.flatnonzero(np.isfinite(d))
    if trim is not None and len(ok):
        keep = max(6, int(np.ceil(trim * len(ok))))
        ok = ok[np.argsort(d[ok], kind="stable")[:keep]]
    q = target.points[j[ok]]
    n = target.normals[j[ok]] if with_normals else None
    return Pairs(moved[ok], q, n, d[ok], ok, j[ok])


def robust_scale(r: NDArray, kernel: str, gate: float, *, floor: float | None = None) -> float:
    """Kernel scale from the residuals themselves: sigma = 1.4826 MAD, then Tukey c = 4.685 sigma and
    Huber k = 1.345 sigma (95 % efficiency under Gaussian noise), kept within [floor, gate] so it
    neither collapses nor exceeds the gate. The default floor is 0.25 gate (Tukey) or 0.05 gate (Huber)."""
    sigma = 1.4826 * float(np.median(np.abs(r))) if len(r) else gate
    if kernel == "tukey":
        return float(np.clip(4.685 * sigma, 0.25 * gate if floor is None else floor, gate))
    return float(np.clip(1.345 * sigma, 0.05 * gate if floor is None else floor, gate))


def kernel_weights(r: NDArray, kernel: str, scale: float) -> NDArray:
    """IRLS weights of a robust kernel for residuals ``r`` (Huber: k = scale, Tukey: c = scale)."""
    a = np.abs(r)
    if kernel == "none":
        return np.ones_like(a)
    if kernel == "huber":
        return np.where(a <= scale, 1.0, scale / np.maximum(a, 1e-300))
    if kernel == "tukey":
        u = np.clip(a / scale, 0.0, 1.0)
        return (1.0 - u * u) ** 2
    raise ParameterError(f"unknown kernel {kernel!r}")


def plane_rows(p: NDArray, n: NDArray) -> NDArray[np.float64]:
    """Jacobian rows of n.(exp(xi) p - q) with respect to a world twist xi = (omega, v) at zero."""
    return np.hstack([np.cross(p, n), n])


def solve_twist(H: NDArray, b: NDArray) -> NDArray[np.float64]:
    """Solve H x = -b with a tiny Levenberg damping (keeps degenerate directions finite)."""
    H = np.array(H, dtype=np.float64)
    H[np.diag_indices_from(H)] += 1e-9 * np.trace(H) / max(len(H) / 6, 1) + 1e-18
    return np.linalg.solve(H, -b)


def plane_step(src: NDArray, tgt: NDArray, n: NDArray, w: NDArray) -> Transform:
    """One Gauss-Newton step of the point-to-plane objective sum w (n.(R s + t - q))^2."""
    r = np.einsum("ij,ij->i", src - tgt, n)
    A = plane_rows(src, n)
    Aw = A * w[:, None]
    return exp_se3(solve_twist(Aw.T @ A, Aw.T @ r))


def point_step(src: NDArray, tgt: NDArray, w: NDArray) -> Transform:
    """Weighted least-squares rigid transform mapping ``src`` onto ``tgt`` (Umeyama without scale)."""
    sw = w.sum()
    cs, ct = (w @ src) / sw, (w @ tgt) / sw
    H = ((src - cs) * w[:, None]).T @ (tgt - ct)
    R = project_to_rotation(H.T)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = ct - R @ cs
    return T


@dataclass(frozen=True, eq=False)
class Step:
    """One robust Gauss-Newton step: the increment, the weights and the kernel scale used."""

    dT: Transform
    weights: NDArray[np.float64]
    residuals: NDArray[np.float64]
    scale: float


def robust_step(
    pairs: Pairs,
    objective: Objective,
    *,
    kernel: str,
    gate: float,
    floor: float | None = None,
    center: NDArray | None = None,
) -> Step:
    """Weights from the kernel (scale from the residuals' MAD), then one step of the objective.
    ``center`` solves about that point (conditioning far from the origin); the step is returned
    in the caller's frame."""
    r = pairs.residuals(objective)
    scale = robust_scale(r, kernel, gate, floor=floor)
    w = kernel_weights(r, kernel, scale)
    c = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64)
    if objective == "point_to_plane":
        dT = plane_step(pairs.p - c, pairs.q - c, pairs.n, w)
    else:
        dT = point_step(pairs.p - c, pairs.q - c, w)
    if center is not None:
        dT = dT.copy()
        dT[:3, 3] += c - dT[:3, :3] @ c
    return Step(dT, w, r, scale)


def agreement(source: NDArray, target: CloudLevel, T: Transform, gate: float) -> tuple[float, float]:
    """(fitness, RMS distance of the inliers) of ``source`` moved by ``T`` against ``target``."""
    d, _ = nearest(target.tree, apply(T, source), gate)
    ok = np.isfinite(d)
    fit = float(ok.mean()) if len(source) else 0.0
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("inf")
    return fit, rmse
