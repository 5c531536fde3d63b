"""What the UI's buttons do, as functions of the tab's state: each builds the job's request model
(the same as the CLI's and the API's) and calls the library or the shared task. No viser here;
the workspace runs these on its worker thread and shows the outcome. Tested in plain pytest."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scanqc.app.requests import InspectRequest, StitchRequest
from scanqc.app.ui.state import Item, WorkspaceState, spacing_hint


def inspect_items(
    state: WorkspaceState, scan: Item, cad: Item, req: InspectRequest, *, on_progress=None, on_preview=None
):
    """Inspect ``scan`` against ``cad``; a trusted fit moves the scan onto the CAD (undoable)."""
    from scanqc.registration import ParameterError, PointCloud
    from scanqc.registration.inspection.pipeline import inspect

    if scan.cloud is None or cad.mesh is None:
        raise ParameterError("pick a scan (point cloud) and a CAD (mesh) to inspect")
    cloud = PointCloud(scan.cloud.points, None, None, scan.name)
    r = inspect(
        cloud,
        cad.mesh,
        config=req.to_config(),
        T_init=req.T_init(),
        seed=req.seed,
        on_progress=on_progress,
        on_preview=on_preview,
    )
    state.set_inspection(r, scan, cad)
    if r.ok:
        state.move(scan, cad.T @ r.T_cad_scan)
    return r


def align_items(state: WorkspaceState, moving: Item, fixed: Item, *, refine_only: bool, on_progress=None, config=None):
    """Automatic alignment (global + ICP), or ICP from the pose shown; a trusted result moves Moving."""
    from scanqc.registration import AlignConfig, ParameterError, align
    from scanqc.registration.transforms import invert

    if moving is fixed:
        raise ParameterError("Moving and Fixed must be different items")
    src = moving.cloud if moving.cloud is not None else moving.mesh
    tgt = fixed.cloud if fixed.cloud is not None else fixed.mesh
    T_init = invert(fixed.T) @ moving.T if refine_only else None
    r = align(src, tgt, config=config or AlignConfig(), T_init=T_init, on_progress=on_progress)
    if r.ok:
        state.move(moving, fixed.T @ r.T_target_source)
    return r


def align_from_pairs(state: WorkspaceState, moving: Item) -> np.ndarray:
    """Move ``moving`` by the rigid motion taking its picked points onto their partners (world frame);
    returns the residual of each pair. Needs three or more complete pairs."""
    from scanqc.registration import ParameterError
    from scanqc.registration.transforms import apply, fit_rigid

    done = state.complete_pairs()
    if len(done) < 3:
        raise ParameterError(f"pick at least 3 pairs ({len(done)} so far)")
    A = np.array([a for a, _ in done])
    B = np.array([b for _, b in done])
    Ta = fit_rigid(A, B)
    state.move(moving, Ta @ moving.T)
    state.pairs = []
    return np.linalg.norm(apply(Ta, A) - B, axis=1)


def stitchable(state: WorkspaceState) -> list[Item]:
    """The scans a stitch takes: point clouds ticked *Include in stitch* (a CAD or a mesh is not a scan)."""
    return [it for it in state.items.values() if it.cloud is not None and it.stitch]


@dataclass(frozen=True, eq=False)
class StitchOutcome:
    result: object  # scanqc.registration.StitchResult
    moved: tuple[Item, ...]
    mesh: object | None  # the fused mesh in the workspace world, or None


def stitch_items(state: WorkspaceState, scans: list[Item], req: StitchRequest, *, on_progress=None) -> StitchOutcome:
    """Stitch the scans in the first one's frame; the first stays where it is shown, the placed ones
    move (one undo step), the fused mesh is returned in the world frame."""
    from scanqc.registration import Mesh, ParameterError, PointCloud, stitch
    from scanqc.registration.transforms import apply

    if len(scans) < 2:
        raise ParameterError("tick at least two scans (Include in stitch, in Files) to stitch them")
    clouds = [PointCloud(it.cloud.points, None, None, it.name, dict(it.cloud.meta)) for it in scans]
    r = stitch(clouds, names=[it.name for it in scans], config=req.to_config(), seed=req.seed, on_progress=on_progress)
    base = scans[0].T
    moved = [it for it in scans if it.name in r.poses]
    if moved:
        state.push([(it.id, it.T) for it in moved])
        for it in moved:
            state.move(it, base @ r.poses[it.name], record=False)
    mesh = None if r.mesh is None else Mesh(apply(base, r.mesh.vertices), r.mesh.faces, f"fused ({r.mesh.name})")
    return StitchOutcome(result=r, moved=tuple(moved), mesh=mesh)


def pick(item: Item, world_origin: np.ndarray, ray_origin, ray_direction, *, spacing: float | None = None):
    """Index and world point of ``item`` under a click ray given in display coordinates (full
    resolution), or None."""
    from scanqc.registration.geometry import pick_point

    W = item.world_points()
    diag = float(np.linalg.norm(np.ptp(W, axis=0)))
    s = spacing if spacing is not None else spacing_hint(W)
    k = pick_point(W, np.asarray(ray_origin) + world_origin, ray_direction, radius=max(0.006 * diag, 2.0 * s))
    return None if k is None else (int(k), W[k])


def place_callout(state: WorkspaceState, ray_origin, ray_direction):
    """A callout at the inspected scan's point under the ray; None when the ray misses the scan."""
    from scanqc.registration import ParameterError

    if state.inspection is None or not state.inspection.ok:
        raise ParameterError("run an inspection, then click the heatmap to place a callout")
    scan, _ = state.inspected()
    hit = pick(scan, state.world_origin, ray_origin, ray_direction, spacing=state.inspection.scan_spacing)
    return None if hit is None else state.add_callout(hit[0])


def add_section(state: WorkspaceState, spec: str):
    """A section of the current inspection (it goes into the report too): the scan points within one
    spacing of the plane, their closest CAD points (computed for those points only) and the outline."""
    from dataclasses import replace

    from scanqc.registration import ParameterError
    from scanqc.registration.inspection.deviation import Surface
    from scanqc.registration.inspection.section import cut, section_plane

    r = state.inspection
    if r is None or not r.ok:
        raise ParameterError("run an inspection, then add a section of it")
    plane = section_plane(spec)
    _, cad = state.inspected()
    thickness = max(2.0 * r.scan_spacing, 1e-12)
    near = np.flatnonzero(np.abs((r.points_cad - plane.point) @ plane.normal) <= thickness / 2)
    closest = np.zeros_like(r.points_cad)
    if len(near):
        closest[near] = Surface(cad.mesh).signed_distance(r.points_cad[near], parity_check=False).closest
    c = cut(plane, r.points_cad, r.deviations, closest, cad.mesh, thickness=thickness)
    state.inspection = replace(r, sections=(*r.sections, c))
    return c


def write_reports(state: WorkspaceState, out: Path, req: InspectRequest) -> dict:
    """Every report file of the current inspection (with its callouts) into ``out``."""
    from scanqc.app.tasks import report_inspection

    scan, cad = state.inspected()
    return report_inspection(
        state.inspection,
        req,
        cad.mesh,
        out=out,
        scan_name=scan.name,
        cad_name=cad.name,
        callouts=[c.to_report() for c in state.callouts],
    )
