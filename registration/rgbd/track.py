"""The steps of :func:`scanqc.registration.rgbd.reconstruct.reconstruct`: odometry, the keyframe pose graph, fusion."""

from __future__ import annotations

import numpy as np

from scanqc.registration.config import AlignConfig
from scanqc.registration.geometry import Mesh, PointCloud
from scanqc.registration.transforms import invert

MODEL_KEYFRAMES = 3  # the model a frame is registered to: the last few keyframes, fused
LOOP_CANDIDATES = 4  # a keyframe tries to close loops with at most this many earlier keyframes, the nearest first
LOOP_RADIUS = 1.5  # metres between the cameras beyond which no loop is tried


def _world(cloud: PointCloud, T) -> PointCloud:
    return PointCloud(cloud.points @ T[:3, :3].T + T[:3, 3], cloud.colors, None, cloud.name)


def _model(clouds, poses, keys, voxel: float) -> PointCloud:
    from scanqc.registration.cloud.preprocess import _downsample_colored

    parts = [_world(clouds[k], poses[k]) for k in keys[-MODEL_KEYFRAMES:]]
    P = np.vstack([p.points for p in parts])
    C = np.vstack([p.colors for p in parts]) if all(p.colors is not None for p in parts) else None
    if C is None:
        from scanqc.registration.cloud.preprocess import voxel_downsample

        return PointCloud(voxel_downsample(P, voxel)[0])
    P, C = _downsample_colored(P, C, voxel)
    return PointCloud(P, C)


def _config(clouds, voxel: float) -> AlignConfig:
    """Colored ICP (point-to-plane without colours) with no robust kernel: consecutive frames overlap
    almost wholly, the pairs' gate is the outlier rejection, and a kernel scaled to the residuals'
    MAD biases the pose on depth noise that is not Gaussian (several times the
    error on the Redwood frames)."""
    colored = all(c.colors is not None for c in clouds)
    return AlignConfig(method="colored" if colored else "point_to_plane", kernel="none", voxel_size=4 * voxel)


def track(clouds, *, keyframe_every: int, voxel: float, say):
    """(poses, keyframes, loop closures, left out) of frame-to-model odometry and the pose graph."""
    from scanqc.registration.pairwise.pipeline import align

    cfg = _config(clouds, voxel)
    poses: list = [np.eye(4)] + [None] * (len(clouds) - 1)
    keys, left, placed = [0], {}, [0]
    for k in range(1, len(clouds)):
        a, b = placed[-1], placed[-2] if len(placed) > 1 else None
        guess = poses[a] if b is None else poses[a] @ invert(poses[b]) @ poses[a]  # constant velocity
        r = align(clouds[k], _model(clouds, poses, keys + [a] * (a not in keys), voxel), config=cfg, T_init=guess)
        say("odometry", 0.05 + 0.6 * k / len(clouds), f"frame {k}: {r.status}")
        if not r.ok:
            left[k] = r.reason
            continue
        poses[k] = r.T_target_source
        placed.append(k)
        if k - keys[-1] >= keyframe_every or k == len(clouds) - 1:
            keys.append(k)
    loops = _close_loops(clouds, poses, keys, cfg, say)
    if loops:
        poses = _optimise(clouds, poses, keys, loops, cfg, voxel)
    return poses, keys, [(i, j) for i, j, _ in loops], left


def _close_loops(clouds, poses, keys, cfg: AlignConfig, say):
    """Keyframe pairs (earlier, later, T_earlier_later) that register from scratch (global stage) and
    agree with the trust checks, beyond the consecutive ones. Each keyframe tries only the
    LOOP_CANDIDATES earlier, non-adjacent keyframes whose cameras are nearest (within LOOP_RADIUS
    under the odometry's poses), so a long sequence costs a few global registrations a keyframe."""
    from dataclasses import replace

    from scanqc.registration.pairwise.pipeline import align

    out = []
    glob = replace(cfg, voxel_size=None)
    for n, i in enumerate(keys):
        earlier = [j for j in keys[: max(n - 1, 0)] if np.linalg.norm(poses[i][:3, 3] - poses[j][:3, 3]) <= LOOP_RADIUS]
        earlier.sort(key=lambda j: float(np.linalg.norm(poses[i][:3, 3] - poses[j][:3, 3])))
        for j in earlier[:LOOP_CANDIDATES]:
            r = align(clouds[i], clouds[j], config=glob)
            if r.ok:
                out.append((j, i, r.T_target_source))
        say("loops", 0.65 + 0.2 * (n + 1) / len(keys), f"keyframe {i}: {len(out)} loop closures")
    return out


def _optimise(clouds, poses, keys, loops, cfg: AlignConfig, voxel: float):
    """Open3D's pose-graph optimisation over the keyframes; the other frames follow their keyframe."""
    from scanqc.registration.kernels.o3d import cloud as o3d_cloud
    from scanqc.registration.kernels.o3d import o3d

    m = o3d()
    R = m.pipelines.registration
    g = R.PoseGraph()
    idx = {k: n for n, k in enumerate(keys)}
    for k in keys:
        g.nodes.append(R.PoseGraphNode(poses[k]))
    pcs = {k: o3d_cloud(clouds[k].points) for k in keys}

    def info(a, b, T):
        return R.get_information_matrix_from_point_clouds(pcs[b], pcs[a], 2 * voxel, T)

    for a, b in zip(keys, keys[1:]):
        T = invert(poses[a]) @ poses[b]
        g.edges.append(R.PoseGraphEdge(idx[b], idx[a], T, info(a, b, T), uncertain=False))
    for a, b, T in loops:
        g.edges.append(R.PoseGraphEdge(idx[b], idx[a], T, info(a, b, T), uncertain=True))
    opt = R.GlobalOptimizationOption(max_correspondence_distance=2 * voxel, edge_prune_threshold=0.25, reference_node=0)
    R.global_optimization(g, R.GlobalOptimizationLevenbergMarquardt(), R.GlobalOptimizationConvergenceCriteria(), opt)
    new = {k: np.asarray(g.nodes[idx[k]].pose) for k in keys}
    out = list(poses)
    for f in range(len(poses)):
        if poses[f] is None:
            continue
        k = max(x for x in keys if x <= f)  # the keyframe a frame follows
        out[f] = new[k] @ invert(poses[k]) @ poses[f]
    return out


def fuse(seq, clouds, poses, *, voxel: float, max_resolution: int = 384) -> Mesh | None:
    """TSDF with colour over the placed frames (Open3D's dense volume over their extent: its hashed
    volumes integrate nothing in the 0.20 CPU build, see scanqc.registration.mesh.fusion); the voxel coarsens
    when the scene needs more than ``max_resolution`` a side. None when no frame is placed."""
    from scanqc.registration.io.rgbd import _image
    from scanqc.registration.kernels.o3d import o3d

    placed = [(f, c, T) for f, c, T in zip(seq.frames, clouds, poses) if T is not None]
    if not placed:
        return None
    m = o3d()
    W = np.vstack([_world(c, T).points[:: max(1, len(c.points) // 20000)] for _, c, T in placed])
    lo, hi = W.min(0), W.max(0)
    trunc = 4 * voxel
    length = float(np.max(hi - lo)) + 4 * trunc
    res = int(min(max_resolution, np.ceil(length / voxel)))
    vol = m.pipelines.integration.UniformTSDFVolume(
        length=length,
        resolution=res,
        sdf_trunc=float(max(trunc, 2 * length / res)),
        color_type=m.pipelines.integration.TSDFVolumeColorType.RGB8,
        origin=(lo - 2 * trunc).reshape(3, 1),
    )
    K = seq.K
    for f, _, T in placed:
        depth = _image(f.depth, depth=True).astype(np.uint16)
        color = (
            _image(f.color, depth=False)[..., :3] if f.color is not None else np.full((*depth.shape, 3), 180, np.uint8)
        )
        h, w = depth.shape
        cam = m.camera.PinholeCameraIntrinsic(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        rgbd = m.geometry.RGBDImage.create_from_color_and_depth(
            m.geometry.Image(np.ascontiguousarray(color.astype(np.uint8))),
            m.geometry.Image(np.ascontiguousarray(depth)),
            depth_scale=seq.depth_scale,
            depth_trunc=4.0,
            convert_rgb_to_intensity=False,
        )
        vol.integrate(rgbd, cam, invert(T))
    mesh = vol.extract_triangle_mesh()
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    if len(F) == 0:
        return None
    return Mesh(V, F, "fused", np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else None)
