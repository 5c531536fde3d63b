"""Joint multi-view ICP: every overlapping pair at once, all poses solved in one system, built on
the ICP core (:mod:`scanqc.registration.icp.core`: kernels, Jacobian rows, damped solve)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.neighbors import nearest
from scanqc.registration.icp.core import kernel_weights, plane_rows, robust_scale, solve_twist
from scanqc.registration.icp.levels import StopReason
from scanqc.registration.transforms import Transform, apply, exp_se3, invert, pose_error, rotate


@dataclass(frozen=True)
class MultiviewReport:
    iterations: int
    reason: StopReason  # "transform_change" | "max_iterations" | "too_few_correspondences"
    pairs: int
    correspondences: int
    rmse_before: float  # RMS point-to-plane residual of the inliers, first iteration
    rmse_after: float
    max_update_deg: float  # largest rotation applied in the last iteration
    max_update: float  # largest translation applied in the last iteration


def _pair_terms(src: NDArray, tgt: CloudLevel, Ts: Transform, Tt: Transform, distance: float):
    """World-frame correspondences of ``src`` (already thinned) against ``tgt`` under the poses."""
    T_ts = invert(Tt) @ Ts
    d, j = nearest(tgt.tree, apply(T_ts, src), distance)
    ok = np.flatnonzero(np.isfinite(d))
    if len(ok) == 0:
        return None
    p = apply(Ts, src[ok])
    q = apply(Tt, tgt.points[j[ok]])
    n = rotate(Tt, tgt.normals[j[ok]])
    return p, q, n


def _normal_equations(levels, thinned, poses, pairs, col: dict, distance: float, kernel: str):
    """H, b of sum_k w (n_t . (T_s p - T_t q))^2 over all pairs (the smaller cloud of each pair
    against the larger), the kept residuals and the number of correspondences."""
    m = 6 * len(col)
    H, b = np.zeros((m, m)), np.zeros(m)
    res_all, n_corr = [], 0
    for a, c in pairs:
        s, t = (a, c) if len(levels[a]) <= len(levels[c]) else (c, a)
        terms = _pair_terms(thinned[s], levels[t], poses[s], poses[t], distance)
        if terms is None:
            continue
        p, q, nrm = terms
        r = np.einsum("ij,ij->i", p - q, nrm)
        w = kernel_weights(r, kernel, robust_scale(r, kernel, distance))
        blocks = [(u, J) for u, J in ((s, plane_rows(p, nrm)), (t, -plane_rows(q, nrm))) if u in col]
        for u, Ju in blocks:
            Jw = Ju * w[:, None]
            cu = col[u]
            b[cu : cu + 6] += Jw.T @ r
            for v, Jv in blocks:
                H[cu : cu + 6, col[v] : col[v] + 6] += Jw.T @ Jv
        res_all.append(r[w > 0])
        n_corr += len(r)
    return H, b, res_all, n_corr


def multiview_refine(
    levels: list[CloudLevel],
    poses: list[Transform],
    pairs: list[tuple[int, int]],
    *,
    reference: int,
    distance: float,
    iterations: int,
    kernel: str = "tukey",
    max_points: int = 1500,
    rotation_tol_deg: float = 3e-3,
    translation_tol: float | None = None,
) -> tuple[list[Transform], MultiviewReport]:
    """Joint point-to-plane ICP over all given overlapping pairs at once.

    Every iteration linearizes the pairs' plane residuals in the poses of all scans (world-frame
    twists, reference fixed) and solves one 6N system, so the residual error is spread over the
    graph instead of accumulating along a chain.
    """
    poses = [np.array(T, dtype=np.float64) for T in poses]
    tol_t = translation_tol if translation_tol is not None else 1e-3 * distance
    thinned = [
        lv.points
        if len(lv.points) <= max_points
        else lv.points[np.sort(np.random.default_rng(k).choice(len(lv.points), size=max_points, replace=False))]
        for k, lv in enumerate(levels)
    ]
    free = [k for k in range(len(poses)) if k != reference]
    col = {k: 6 * i for i, k in enumerate(free)}
    rmse0 = rmse = float("nan")
    reason, it, n_corr, max_r, max_t = "max_iterations", 0, 0, 0.0, 0.0
    for it in range(1, iterations + 1):
        H, b, res_all, n_corr = _normal_equations(levels, thinned, poses, pairs, col, distance, kernel)
        if n_corr < 6 * max(1, len(free)):
            reason = "too_few_correspondences"
            break
        allr = np.concatenate(res_all) if res_all else np.zeros(0)
        rmse = float(np.sqrt(np.mean(allr**2))) if len(allr) else float("inf")
        rmse0 = rmse if it == 1 else rmse0
        x = solve_twist(H, b)
        max_r = max_t = 0.0
        for k in free:
            dT = exp_se3(x[col[k] : col[k] + 6])
            poses[k] = dT @ poses[k]
            ang, tr = pose_error(dT, np.eye(4))
            max_r, max_t = max(max_r, ang), max(max_t, tr)
        if max_r < rotation_tol_deg and max_t < tol_t:
            reason = "transform_change"
            break
    report = MultiviewReport(
        iterations=it,
        reason=reason,
        pairs=len(pairs),
        correspondences=n_corr,
        rmse_before=rmse0,
        rmse_after=rmse,
        max_update_deg=max_r,
        max_update=max_t,
    )
    return poses, report


def multiview_voxels(voxel: float, finest: float) -> list[float]:
    """The joint ICP's schedule: from half the global voxel, halving, down to the finest level."""
    voxels = [voxel / 2]
    while voxels[-1] / 2 > finest * 1.01:
        voxels.append(voxels[-1] / 2)
    if voxels[-1] > finest * 1.01:
        voxels.append(finest)
    return voxels


def overlapping_pairs(prepared, placed, poses: dict, graph_keys, *, voxel: float, min_overlap: float) -> dict:
    """Every placed pair whose overlap under the graph's poses (share of coarse points within one
    global voxel) reaches ``min_overlap``, and every graph edge: pair -> overlap."""
    coarse = {i: prepared[i].level(voxel, denoise=True) for i in placed}
    out = {}
    for a in range(len(placed)):
        for b in range(a + 1, len(placed)):
            s, t = placed[a], placed[b]
            d, _ = nearest(coarse[t].tree, apply(invert(poses[t]) @ poses[s], coarse[s].points), voxel)
            ov = float(np.isfinite(d).mean())
            if ov >= min_overlap or (s, t) in graph_keys:
                out[(s, t)] = ov
    return out


@dataclass(frozen=True, eq=False)
class RefineStage:
    poses: dict  # placed scan -> T_world_scan (local frames) after the joint ICP
    overlap: dict  # the pairs it used -> their overlap under the graph's poses
    report: MultiviewReport | None  # the finest level's report (None when it did not run)


def refine_poses(
    prepared, placed, root: int, poses: dict, overlap: dict, *, voxels, iterations: int, kernel: str, say
) -> RefineStage:
    """Joint multi-view ICP over the overlapping pairs, coarse to fine (a few iterations per level,
    ``iterations`` at the finest)."""
    keys = sorted(overlap)
    if iterations <= 0 or not keys:
        return RefineStage(poses=dict(poses), overlap=overlap, report=None)
    idx = {i: m for m, i in enumerate(placed)}
    pairs = [(idx[s], idx[t]) for s, t in keys]
    new = [poses[i] for i in placed]
    rep = None
    for k, v in enumerate(voxels):
        say(0.7 + 0.08 * k / len(voxels), f"joint ICP over {len(pairs)} overlapping pairs at voxel {v:.4g}")
        new, rep = multiview_refine(
            [prepared[i].level(v) for i in placed],
            new,
            pairs,
            reference=idx[root],
            distance=2.0 * v,
            iterations=iterations if k == len(voxels) - 1 else min(5, iterations),
            kernel=kernel,
        )
    return RefineStage(poses={i: new[idx[i]] for i in placed}, overlap=overlap, report=rep)
