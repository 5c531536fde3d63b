"""Coarse-to-fine ICP: point-to-point, point-to-plane (the ICP core's robust step, trimming),
colored ICP (:mod:`.colored`), NDT (:mod:`.ndt`) and generalized ICP (small_gicp). Each level
reports why it stopped.

Our point-to-plane / point-to-point loop is :func:`.core.robust_step` on the (optionally robust-weighted,
optionally trimmed) residuals of nearest-neighbour pairs found in a scipy KD-tree built once per
level; it exists because Open3D's ICP reports neither iterations nor the reason it stopped and has
no trimming (see bench/align.py for the speed comparison of the whole pipeline).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from scanqc.registration.cloud.colors import intensity
from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.config import Convergence, IcpLevel
from scanqc.registration.icp.colored import colored_step
from scanqc.registration.icp.core import agreement, correspond, robust_step
from scanqc.registration.transforms import Transform, apply, rotation_angle_deg

StopReason = Literal["transform_change", "relative_change", "max_iterations", "too_few_correspondences"]
REASONS = get_args(StopReason)


@dataclass(frozen=True)
class LevelReport:
    voxel: float
    max_correspondence_distance: float
    iterations: int
    reason: StopReason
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


def refine_level(
    src: CloudLevel,
    tgt: CloudLevel,
    T: Transform,
    level: IcpLevel,
    *,
    method: str,
    kernel: str,
    trim: float | None,
    conv: Convergence,
) -> tuple[Transform, LevelReport]:
    t0 = time.perf_counter()
    dist = level.distance
    S = src.points
    gray_s = intensity(src.colors) if method == "colored" else None
    if level.max_source_points is not None and len(S) > level.max_source_points:
        keep = np.sort(np.random.default_rng(len(S)).choice(len(S), size=level.max_source_points, replace=False))
        S = S[keep]
        gray_s = None if gray_s is None else gray_s[keep]
    prev: tuple[float, float] | None = None
    reason, it = "max_iterations", 0
    for it in range(1, level.max_iterations + 1):  # noqa: B007 (the count is read after the loop)
        pairs = correspond(tgt, apply(T, S), dist, trim=trim, with_normals=method in ("point_to_plane", "colored"))
        if len(pairs) < 6:
            reason = "too_few_correspondences"
            break
        fit, rmse = len(pairs) / len(S), float(np.sqrt(np.mean(pairs.d**2)))
        if method == "colored":
            dT = colored_step(
                pairs,
                tgt.color_gradients[pairs.target],
                intensity(tgt.colors)[pairs.target],
                gray_s[pairs.index],
                kernel=kernel,
                gate=dist,
            )
        else:
            dT = robust_step(pairs, method, kernel=kernel, gate=dist).dT
        T = dT @ T
        if (
            rotation_angle_deg(dT[:3, :3]) < conv.rotation_deg
            and np.linalg.norm(dT[:3, 3]) < conv.translation * level.voxel
        ):
            reason = "transform_change"
            break
        if (
            prev is not None
            and abs(fit - prev[0]) <= conv.relative_fitness * max(prev[0], 1e-12)
            and abs(rmse - prev[1]) <= conv.relative_rmse * max(prev[1], 1e-12)
        ):
            reason = "relative_change"
            break
        prev = (fit, rmse)
    fit, rmse = agreement(S, tgt, T, dist)  # on the (thinned) source the level used
    rep = LevelReport(
        voxel=level.voxel,
        max_correspondence_distance=dist,
        iterations=it,
        reason=reason,
        fitness=fit,
        inlier_rmse=rmse,
        n_source=len(S),
        n_target=len(tgt),
        time_s=time.perf_counter() - t0,
    )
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
        tpc,
        spc,
        ttree,
        init_T_target_source=T,
        registration_type="GICP",
        max_correspondence_distance=dist,
        num_threads=threads,
        max_iterations=level.max_iterations,
        rotation_epsilon=np.radians(max(conv.rotation_deg, 1e-6)),
        translation_epsilon=conv.translation * level.voxel,
    )
    T = np.asarray(res.T_target_source, dtype=np.float64)
    fit, rmse = agreement(src.points, tgt, T, dist)
    reason = "transform_change" if res.converged else "max_iterations"
    rep = LevelReport(
        voxel=level.voxel,
        max_correspondence_distance=dist,
        iterations=int(res.iterations),
        reason=reason,
        fitness=fit,
        inlier_rmse=rmse,
        n_source=len(src),
        n_target=len(tgt),
        time_s=time.perf_counter() - t0,
    )
    return T, rep


def _level_ndt(src: CloudLevel, tgt: CloudLevel, T: Transform, level: IcpLevel, *, conv: Convergence):
    """NDT at one level: the target's Gaussians on cells of three voxels (scanqc.registration.icp.ndt)."""
    from scanqc.registration.icp.ndt import ndt_grid, ndt_step

    t0 = time.perf_counter()
    dist = level.distance
    grid = ndt_grid(tgt.points, 3.0 * level.voxel)
    S = src.points
    if level.max_source_points is not None and len(S) > level.max_source_points:
        S = S[np.sort(np.random.default_rng(len(S)).choice(len(S), size=level.max_source_points, replace=False))]
    reason, it = "max_iterations", 0
    for it in range(1, level.max_iterations + 1):  # noqa: B007 (the count is read after the loop)
        dT, n, _ = ndt_step(grid, apply(T, S), 1.5 * grid.cell)
        if n < 6:
            reason = "too_few_correspondences"
            break
        T = dT @ T
        if (
            rotation_angle_deg(dT[:3, :3]) < conv.rotation_deg
            and np.linalg.norm(dT[:3, 3]) < conv.translation * level.voxel
        ):
            reason = "transform_change"
            break
    fit, rmse = agreement(S, tgt, T, dist)
    rep = LevelReport(
        voxel=level.voxel,
        max_correspondence_distance=dist,
        iterations=it,
        reason=reason,
        fitness=fit,
        inlier_rmse=rmse,
        n_source=len(S),
        n_target=len(tgt),
        time_s=time.perf_counter() - t0,
    )
    return T, rep


def refine_levels(
    src_levels: list[CloudLevel],
    tgt_levels: list[CloudLevel],
    levels: tuple[IcpLevel, ...],
    *,
    T_init: Transform,
    method: str = "point_to_plane",
    kernel: str = "tukey",
    trim: float | None = None,
    convergence: Convergence = Convergence(),
    on_level=None,
) -> IcpResult:
    """Run ICP level by level on prepared clouds (one CloudLevel per IcpLevel, coarse first)."""
    T = np.array(T_init, dtype=np.float64)
    reports = []
    for k, (lv, s, t) in enumerate(zip(levels, src_levels, tgt_levels)):
        if method == "gicp":
            T, rep = _level_gicp(s, t, T, lv, conv=convergence)
        elif method == "ndt":
            T, rep = _level_ndt(s, t, T, lv, conv=convergence)
        else:
            T, rep = refine_level(s, t, T, lv, method=method, kernel=kernel, trim=trim, conv=convergence)
        reports.append(rep)
        if on_level is not None:
            on_level(k, rep)
    last = reports[-1]
    return IcpResult(T_target_source=T, fitness=last.fitness, inlier_rmse=last.inlier_rmse, levels=tuple(reports))
