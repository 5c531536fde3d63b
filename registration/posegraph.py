"""Global consistency for many scans: edge information matrices, Open3D's pose-graph optimization
with line-process pruning of loop closures, edge residual checks, and a joint multi-view ICP.

Poses are ``T_world_scan`` (maps scan points into the world frame); an edge ``(s, t, T_ts)`` measures
``inv(T_world_t) @ T_world_s``, Open3D's PoseGraphEdge convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._o3d import cloud as _pc
from ._o3d import o3d
from .icp import kernel_weights, robust_scale
from .preprocess import CloudLevel, nearest
from .transforms import Transform, apply, exp_se3, invert, pose_error, rotate


@dataclass(frozen=True, eq=False)
class GraphEdge:
    """One measured relative pose between two scans (local frames)."""

    source: int
    target: int
    T_target_source: Transform
    information: NDArray[np.float64]  # (6, 6), Open3D order (rx, ry, rz, tx, ty, tz)
    uncertain: bool  # loop closure (may be pruned) rather than a spanning-tree edge


def information(src: CloudLevel, tgt: CloudLevel, T: Transform, distance: float) -> NDArray[np.float64]:
    """Open3D's information matrix of an edge from the inlier correspondences at ``distance``."""
    reg = o3d().pipelines.registration
    return np.asarray(reg.get_information_matrix_from_point_clouds(_pc(src.points), _pc(tgt.points), float(distance), T))


def edge_residual(poses: list[Transform], e: GraphEdge) -> tuple[float, float]:
    """(rotation deg, translation) between the edge's measurement and what the poses imply."""
    implied = invert(poses[e.target]) @ poses[e.source]
    return pose_error(e.T_target_source, implied)


def optimize(
    poses: list[Transform], edges: list[GraphEdge], *, reference: int, distance: float, prune_threshold: float
) -> tuple[list[Transform], list[bool]]:
    """Levenberg-Marquardt pose-graph optimization (Open3D) with the reference node fixed.

    Returns the optimized poses and, per input edge, whether it survived the line-process pruning
    (only uncertain edges can be pruned)."""
    reg = o3d().pipelines.registration
    pg = reg.PoseGraph()
    for T in poses:
        pg.nodes.append(reg.PoseGraphNode(np.asarray(T, dtype=np.float64)))
    for e in edges:
        pg.edges.append(reg.PoseGraphEdge(e.source, e.target, e.T_target_source, e.information, uncertain=e.uncertain))
    option = reg.GlobalOptimizationOption(
        max_correspondence_distance=float(distance), edge_prune_threshold=float(prune_threshold),
        preference_loop_closure=1.0, reference_node=int(reference),
    )
    reg.global_optimization(pg, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(), option)
    out = [np.asarray(n.pose, dtype=np.float64).copy() for n in pg.nodes]
    survivors = {(int(e.source_node_id), int(e.target_node_id)) for e in pg.edges}
    kept = [(e.source, e.target) in survivors for e in edges]
    # express the poses relative to the reference node (Open3D keeps it fixed, but be exact)
    base = invert(out[reference]) @ poses[reference]
    return [base @ T for T in out], kept


@dataclass(frozen=True)
class MultiviewReport:
    iterations: int
    reason: str  # "transform_change" | "max_iterations" | "too_few_correspondences"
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


def multiview_refine(
    levels: list[CloudLevel], poses: list[Transform], pairs: list[tuple[int, int]], *, reference: int,
    distance: float, iterations: int, kernel: str = "tukey", max_points: int = 1500,
    rotation_tol_deg: float = 3e-3, translation_tol: float | None = None,
) -> tuple[list[Transform], MultiviewReport]:
    """Joint point-to-plane ICP over all given overlapping pairs at once (the smaller cloud of
    each pair against the larger one).

    Every iteration linearizes sum_k w (n_t . (T_s p - T_t q))^2 over all pairs in the poses of all
    scans (world-frame twists, reference fixed) and solves one sparse-structured 6N system, so the
    residual error is spread over the graph instead of accumulating along a chain.
    """
    n = len(poses)
    poses = [np.array(T, dtype=np.float64) for T in poses]
    tol_t = translation_tol if translation_tol is not None else 1e-3 * distance
    thinned = []
    for k, lv in enumerate(levels):
        P = lv.points
        if len(P) > max_points:
            P = P[np.sort(np.random.default_rng(k).choice(len(P), size=max_points, replace=False))]
        thinned.append(P)
    free = [k for k in range(n) if k != reference]
    col = {k: 6 * i for i, k in enumerate(free)}
    rmse0 = rmse = float("nan")
    reason, it, n_corr, max_r, max_t = "max_iterations", 0, 0, 0.0, 0.0
    for it in range(1, iterations + 1):
        H = np.zeros((6 * len(free), 6 * len(free)))
        b = np.zeros(6 * len(free))
        res_all, n_corr = [], 0
        for a, c in pairs:
            for s, t in (((a, c) if len(levels[a]) <= len(levels[c]) else (c, a)),):
                terms = _pair_terms(thinned[s], levels[t], poses[s], poses[t], distance)
                if terms is None:
                    continue
                p, q, nrm = terms
                r = np.einsum("ij,ij->i", p - q, nrm)
                w = kernel_weights(r, kernel, robust_scale(r, kernel, distance))
                Js = np.hstack([np.cross(p, nrm), nrm])
                Jt = -np.hstack([np.cross(q, nrm), nrm])
                blocks = [(s, Js), (t, Jt)]
                for u, Ju in blocks:
                    if u not in col:
                        continue
                    cu = col[u]
                    Jw = Ju * w[:, None]
                    b[cu:cu + 6] += Jw.T @ r
                    for v, Jv in blocks:
                        if v in col:
                            cv = col[v]
                            H[cu:cu + 6, cv:cv + 6] += Jw.T @ Jv
                res_all.append(r[w > 0])
                n_corr += len(r)
        if n_corr < 6 * max(1, len(free)):
            reason = "too_few_correspondences"
            break
        allr = np.concatenate(res_all) if res_all else np.zeros(0)
        rmse = float(np.sqrt(np.mean(allr**2))) if len(allr) else float("inf")
        if it == 1:
            rmse0 = rmse
        H[np.diag_indices_from(H)] += 1e-9 * np.trace(H) / max(len(H), 1) + 1e-18
        x = np.linalg.solve(H, -b)
        max_r = max_t = 0.0
        for k in free:
            dT = exp_se3(x[col[k]:col[k] + 6])
            poses[k] = dT @ poses[k]
            ang, tr = pose_error(dT, np.eye(4))
            max_r, max_t = max(max_r, ang), max(max_t, tr)
        if max_r < rotation_tol_deg and max_t < tol_t:
            reason = "transform_change"
            break
    report = MultiviewReport(it, reason, len(pairs), n_corr, rmse0, rmse, max_r, max_t)
    return poses, report
