"""Global consistency for many scans: edge information matrices, Open3D's pose-graph optimization
with line-process pruning of loop closures, and edge residual checks.

Poses are ``T_world_scan`` (maps scan points into the world frame); an edge ``(s, t, T_ts)`` measures
``inv(T_world_t) @ T_world_s``, Open3D's PoseGraphEdge convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.kernels.o3d import cloud as _pc
from scanqc.registration.kernels.o3d import o3d
from scanqc.registration.transforms import Transform, invert, pose_error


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
    return np.asarray(
        reg.get_information_matrix_from_point_clouds(_pc(src.points), _pc(tgt.points), float(distance), T)
    )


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
        max_correspondence_distance=float(distance),
        edge_prune_threshold=float(prune_threshold),
        preference_loop_closure=1.0,
        reference_node=int(reference),
    )
    reg.global_optimization(
        pg, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(), option
    )
    out = [np.asarray(n.pose, dtype=np.float64).copy() for n in pg.nodes]
    survivors = {(int(e.source_node_id), int(e.target_node_id)) for e in pg.edges}
    kept = [(e.source, e.target) in survivors for e in edges]
    # express the poses relative to the reference node (Open3D keeps it fixed, but be exact)
    base = invert(out[reference]) @ poses[reference]
    return [base @ T for T in out], kept


@dataclass(frozen=True, eq=False)
class GraphStage:
    """The optimized graph: poses of the placed scans (local frames), the edges it kept with their
    information matrices, and the edges it rejected (pruned, or disagreeing after optimization)."""

    poses: dict[int, Transform]
    keys: tuple[tuple[int, int], ...]
    information: dict
    rejected: dict


def optimize_graph(
    prepared,
    usable,
    tree,
    placed: list[int],
    root: int,
    poses: dict[int, Transform],
    local: dict,
    *,
    voxel: float,
    finest: float,
    config,
) -> GraphStage:
    """Pose graph over the trusted, consistent pairs among the placed scans (tree edges certain, the
    rest loop closures), optimized up to three times: an edge pruned by the line process, or whose
    measurement disagrees with the optimized poses by more than the limits, is rejected and the
    graph optimized again without it."""
    idx = {i: m for m, i in enumerate(placed)}
    coarse = {i: prepared[i].level(voxel, denoise=True) for i in placed}
    tau_c = 2.0 * voxel
    keys = [k for k in sorted(usable) if k[0] in idx and k[1] in idx]
    tree_set = set(tree)
    info = {k: information(coarse[k[0]], coarse[k[1]], local[k], tau_c) for k in keys}
    trans_lim = config.max_edge_translation_factor * finest
    rejected: dict = {}
    node_poses = [poses[i] for i in placed]
    for _ in range(3):
        gedges = [GraphEdge(idx[s], idx[t], local[(s, t)], info[(s, t)], (s, t) not in tree_set) for s, t in keys]
        node_poses, kept = optimize(
            [poses[i] for i in placed],
            gedges,
            reference=idx[root],
            distance=tau_c,
            prune_threshold=config.edge_prune_threshold,
        )
        for k, e, kp in zip(keys, gedges, kept):
            rot, tr = edge_residual(node_poses, e)
            if not kp:
                rejected[k] = f"pruned by the pose graph (line process), residual {rot:.2f} deg / {tr:.3g}"
            elif rot > config.max_edge_rotation_deg or tr > trans_lim:
                rejected[k] = f"disagrees with the optimized graph by {rot:.2f} deg / {tr:.3g}"
        if all(k not in rejected for k in keys):
            break
        keys = [k for k in keys if k not in rejected]
    return GraphStage(
        poses={i: node_poses[idx[i]] for i in placed}, keys=tuple(keys), information=info, rejected=rejected
    )
