"""Coarse-to-fine ICP: point-to-point, point-to-plane (own solver, robust kernels, trimming) and
generalized ICP (small_gicp). Each level reports why it stopped.

Our point-to-plane / point-to-point loop is a Gauss-Newton step on the (optionally robust-weighted,
optionally trimmed) residuals of nearest-neighbour pairs found in a scipy KD-tree built once per
level; it exists because Open3D's ICP reports neither iterations nor the reason it stopped and has
no trimming (see bench/align.py for the speed comparison of the whole pipeline).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import Convergence, IcpLevel
from .errors import ParameterError
from .preprocess import CloudLevel, nearest
from .transforms import Transform, apply, exp_se3, project_to_rotation, rotation_angle_deg

REASONS = ("transform_change", "relative_change", "max_iterations", "too_few_correspondences")


@dataclass(frozen=True)
class LevelReport:
    voxel: float
    max_correspondence_distance: float
    iterations: int
    reason: str
    fitness: float
    inlier_rmse: float
    n_source: int
    n_target: int
    time_s: float


@dataclass(frozen=True, eq=False)
class IcpResult:
    T_target_source: Transform
    fitness: float
    inlier_rmse: float
    levels: tuple[LevelReport, ...]

    @property
    def iterations(self) -> tuple[int, ...]:
        return tuple(lv.iterations for lv in self.levels)


def robust_scale(r: NDArray, kernel: str, dist: float) -> float:
    """Kernel scale from the residuals themselves: sigma = 1.4826 MAD, then Tukey c = 4.685 sigma
    and Huber k = 1.345 sigma (95 % efficiency under Gaussian noise), kept within
    [0.25, 1] x dist (Tukey) or [0.05, 1] x dist (Huber) so it neither collapses nor exceeds the gate."""
    sigma = 1.4826 * float(np.median(np.abs(r))) if len(r) else dist
    if kernel == "tukey":
        return float(np.clip(4.685 * sigma, 0.25 * dist, dist))
    return float(np.clip(1.345 * sigma, 0.05 * dist, dist))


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


def _kabsch(src: NDArray, tgt: NDArray, w: NDArray) -> Transform:
    """Weighted least-squares rigid transform mapping ``src`` onto ``tgt`` (Umeyama without scale)."""
    sw = w.sum()
    cs, ct = (w @ src) / sw, (w @ tgt) / sw
    H = ((src - cs) * w[:, None]).T @ (tgt - ct)
    R = project_to_rotation(H.T)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = ct - R @ cs
    return T


def plane_step(src: NDArray, tgt: NDArray, n: NDArray, w: NDArray) -> Transform:
    """One Gauss-Newton step of the point-to-plane objective sum w (n.(R s + t - q))^2."""
    r = np.einsum("ij,ij->i", src - tgt, n)
    A = np.hstack([np.cross(src, n), n])
    Aw = A * w[:, None]
    H = Aw.T @ A
    b = Aw.T @ r
    H[np.diag_indices(6)] += 1e-9 * np.trace(H) + 1e-18
    return exp_se3(np.linalg.solve(H, -b))


def _evaluate(tree, P: NDArray, T: Transform, dist: float) -> tuple[float, float, NDArray, NDArray]:
    d, j = nearest(tree, apply(T, P), dist)
    ok = np.isfinite(d)
    fit = float(ok.mean()) if len(P) else 0.0
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("inf")
    return fit, rmse, d, j


def refine_level(
    src: CloudLevel, tgt: CloudLevel, T: Transform, level: IcpLevel, *, method: str, kernel: str,
    trim: float | None, conv: Convergence,
) -> tuple[Transform, LevelReport]:
    t0 = time.perf_counter()
    dist = level.distance
    S = src.points
    if level.max_source_points is not None and len(S) > level.max_source_points:
        pick = np.random.default_rng(len(S)).choice(len(S), size=level.max_source_points, replace=False)
        S = S[np.sort(pick)]
    prev: tuple[float, float] | None = None
    reason, it = "max_iterations", 0
    for it in range(1, level.max_iterations + 1):
        Sx = apply(T, S)
        d, j = nearest(tgt.tree, Sx, dist)
        ok = np.flatnonzero(np.isfinite(d))
        if trim is not None and len(ok):
            keep = max(6, int(np.ceil(trim * len(ok))))
            ok = ok[np.argsort(d[ok])[:keep]]
        if len(ok) < 6:
            reason = "too_few_correspondences"
            break
        s, q = Sx[ok], tgt.points[j[ok]]
        fit, rmse = len(ok) / len(S), float(np.sqrt(np.mean(d[ok] ** 2)))
        if method == "point_to_plane":
            nrm = tgt.normals[j[ok]]
            r = np.einsum("ij,ij->i", s - q, nrm)
            w = kernel_weights(r, kernel, robust_scale(r, kernel, dist))
            dT = plane_step(s, q, nrm, w)
        else:
            w = kernel_weights(d[ok], kernel, robust_scale(d[ok], kernel, dist))
            dT = _kabsch(s, q, w)
        T = dT @ T
        if rotation_angle_deg(dT[:3, :3]) < conv.rotation_deg and np.linalg.norm(dT[:3, 3]) < conv.translation * level.voxel:
            reason = "transform_change"
            break
        if prev is not None and abs(fit - prev[0]) <= conv.relative_fitness * max(prev[0], 1e-12) and abs(
            rmse - prev[1]
        ) <= conv.relative_rmse * max(prev[1], 1e-12):
            reason = "relative_change"
            break
        prev = (fit, rmse)
    fit, rmse, _, _ = _evaluate(tgt.tree, S, T, dist)  # on the (thinned) source the level used
    rep = LevelReport(level.voxel, dist, it, reason, fit, rmse, len(S), len(tgt), time.perf_counter() - t0)
    return T, rep


def _level_gicp(src: CloudLevel, tgt: CloudLevel, T: Transform, level: IcpLevel, *, conv: Convergence):
    import small_gicp

    t0 = time.perf_counter()
    threads = os.cpu_count() or 1
    dist = level.distance
    clouds = []
    for lv in (tgt, src):
        pc = small_gicp.PointCloud(np.ascontiguousarray(lv.points))
        tree = small_gicp.KdTree(pc, num_threads=threads)
        small_gicp.estimate_covariances(pc, tree, num_neighbors=20, num_threads=threads)
        clouds.append((pc, tree))
    (tpc, ttree), (spc, _) = clouds
    res = small_gicp.align(
        tpc, spc, ttree, init_T_target_source=T, registration_type="GICP",
        max_correspondence_distance=dist, num_threads=threads, max_iterations=level.max_iterations,
        rotation_epsilon=np.radians(max(conv.rotation_deg, 1e-6)), translation_epsilon=conv.translation * level.voxel,
    )
    T = np.asarray(res.T_target_source, dtype=np.float64)
    fit, rmse, _, _ = _evaluate(tgt.tree, src.points, T, dist)
    reason = "transform_change" if res.converged else "max_iterations"
    rep = LevelReport(level.voxel, dist, int(res.iterations), reason, fit, rmse, len(src), len(tgt), time.perf_counter() - t0)
    return T, rep


def refine_levels(
    src_levels: list[CloudLevel], tgt_levels: list[CloudLevel], levels: tuple[IcpLevel, ...], *,
    T_init: Transform, method: str = "point_to_plane", kernel: str = "tukey", trim: float | None = None,
    convergence: Convergence = Convergence(), on_level=None,
) -> IcpResult:
    """Run ICP level by level on prepared clouds (one CloudLevel per IcpLevel, coarse first)."""
    T = np.array(T_init, dtype=np.float64)
    reports = []
    for k, (lv, s, t) in enumerate(zip(levels, src_levels, tgt_levels)):
        if method == "gicp":
            T, rep = _level_gicp(s, t, T, lv, conv=convergence)
        else:
            T, rep = refine_level(s, t, T, lv, method=method, kernel=kernel, trim=trim, conv=convergence)
        reports.append(rep)
        if on_level is not None:
            on_level(k, rep)
    last = reports[-1]
    return IcpResult(T, last.fitness, last.inlier_rmse, tuple(reports))
