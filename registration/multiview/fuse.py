"""The last stage of a stitch: every placed scan posed in the world frame with oriented normals,
the merged cloud, and the fused surface (TSDF from each scan's sensor viewpoint, or Poisson)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.neighbors import nearest
from scanqc.registration.geometry import Mesh
from scanqc.registration.transforms import apply, rotate


@dataclass(frozen=True, eq=False)
class FusionStage:
    mesh: Mesh | None  # world frame of the root scan's file coordinates
    merged_points: NDArray
    merged_normals: NDArray
    views: dict  # scan index -> (sensor origin in the root's file frame, estimated?)
    warnings: tuple[str, ...]
    merge_s: float
    fusion_s: float
    repair: dict | None = None  # scanqc.registration.mesh.watertight.RepairReport.to_dict() when asked


def _posed(p, pose, fine, vp, fusion: str):
    """A scan's points and full-resolution normals in the world frame (each point takes the normal
    of its nearest finest-level point), flipped towards its viewpoint; and that viewpoint."""
    from scanqc.registration.mesh.fusion import estimate_viewpoint, known_viewpoint

    Pw = apply(pose, p.points)
    _, j = nearest(fine.tree, p.points)
    Nw = rotate(pose, fine.normals[j])
    note = None
    if vp is not None:
        view = known_viewpoint(Pw, apply(pose, np.asarray(vp, dtype=np.float64)[None] - p.origin)[0])
    else:
        view = estimate_viewpoint(apply(pose, fine.points), rotate(pose, fine.normals))
        if view.agreement < 0.6 and fusion == "tsdf":
            note = (
                f"{p.name} does not look like a single view ({100 * view.agreement:.0f}% of its normals face one "
                "direction): its TSDF depth image keeps only the side facing the estimated viewpoint"
            )
    flip = np.einsum("ij,ij->i", Nw, view.origin - Pw) < 0
    Nw[flip] *= -1.0
    return Pw, Nw, view, note


def fuse(prepared, placed, root: int, poses: dict, *, finest: float, sensors: dict, config, say) -> FusionStage:
    """Merged cloud (one point per ``merge_voxel``) and the fused mesh, both shifted back to the
    root scan's file frame. ``sensors`` gives known sensor origins (scan frame) by name."""
    import time

    from scanqc.registration.mesh.fusion import merge, poisson_fuse, tsdf_fuse

    t0 = time.perf_counter()
    pts, nrm, views, warnings = [], [], [], []
    for k, i in enumerate(placed):
        say(0.78 + 0.1 * k / len(placed), f"posing {prepared[i].name}")
        Pw, Nw, view, note = _posed(
            prepared[i], poses[i], prepared[i].level(finest), sensors.get(prepared[i].name), config.fusion
        )
        pts.append(Pw)
        nrm.append(Nw)
        views.append(view)
        warnings += [note] if note else []
    merge_voxel = config.merge_voxel or float(np.median([p.spacing for p in prepared]))
    fusion_voxel = config.fusion_voxel or 2.0 * float(np.median([prepared[i].spacing for i in placed]))
    o_root = prepared[root].origin
    merged, merged_n = merge(pts, nrm, merge_voxel)
    t1 = time.perf_counter()
    mesh = None
    if config.fusion == "tsdf":
        say(0.9, f"TSDF integration of {len(placed)} depth images, voxel {fusion_voxel:.4g}")
        mesh, _, used = tsdf_fuse(
            pts, views, voxel=fusion_voxel, pixel=float(np.median([prepared[i].spacing for i in placed]))
        )
        if used > 1.01 * fusion_voxel:
            warnings.append(f"TSDF voxel raised from {fusion_voxel:.4g} to {used:.4g} to bound the volume's memory")
        if any(v.estimated for v in views):
            warnings.append(
                f"no sensor origin in {sum(v.estimated for v in views)} scan(s): TSDF viewpoints estimated "
                "from their normals"
            )
    elif config.fusion == "poisson":
        say(0.9, f"screened Poisson on {len(merged)} points")
        mesh = poisson_fuse(merged, merged_n, voxel=fusion_voxel)
    repair = None
    if mesh is not None and (config.watertight or config.max_triangles):
        say(
            0.96,
            "repairing the mesh (pymeshlab)"
            if config.watertight
            else f"decimating to {config.max_triangles:,} triangles",
        )
        mesh, repair = _repaired(mesh, config, warnings)
    if mesh is not None:
        mesh = Mesh(mesh.vertices + o_root, mesh.faces, mesh.name)
    return FusionStage(
        mesh=mesh,
        merged_points=merged + o_root,
        merged_normals=merged_n,
        views={i: (v.origin + o_root, v.estimated) for i, v in zip(placed, views)},
        warnings=tuple(warnings),
        merge_s=t1 - t0,
        fusion_s=time.perf_counter() - t1,
        repair=repair,
    )


def _repaired(mesh: Mesh, config, warnings: list) -> tuple[Mesh, dict]:
    from scanqc.registration.mesh.watertight import decimate, make_watertight

    if not config.watertight:
        out, rep = decimate(mesh, config.max_triangles)
        return out, rep.to_dict()
    out, rep = make_watertight(mesh, max_triangles=config.max_triangles)
    if not rep.watertight:
        warnings.append(f"the mesh could not be made watertight: {rep.summary}")
    return out, rep.to_dict()
