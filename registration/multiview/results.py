"""What a stitch returns: one report per input scan, one per measured pair, and the whole result."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.geometry import Mesh
from scanqc.registration.multiview.refine import MultiviewReport
from scanqc.registration.result import EdgeKind, EdgeStatus, ScanStatus, StitchStatus, check_literal, jsonable
from scanqc.registration.transforms import Transform


@dataclass(frozen=True, eq=False)
class ScanReport:
    """What happened to one input scan."""

    name: str
    status: ScanStatus
    reason: str
    n_points: int = 0
    spacing: float | None = None
    T_world_scan: Transform | None = None
    viewpoint: NDArray | None = None  # sensor position used for fusion (world frame)
    viewpoint_estimated: bool | None = None

    def __post_init__(self) -> None:
        check_literal("status", self.status, ScanStatus)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "status": self.status,
            "reason": self.reason,
            "n_points": self.n_points,
            "spacing": self.spacing,
            "T_world_scan": None if self.T_world_scan is None else np.asarray(self.T_world_scan).tolist(),
            "viewpoint": None if self.viewpoint is None else np.asarray(self.viewpoint).tolist(),
            "viewpoint_estimated": self.viewpoint_estimated,
        }


@dataclass(frozen=True, eq=False)
class StitchEdge:
    """One pairwise measurement between two scans and its fate in the graph."""

    source: str
    target: str
    kind: EdgeKind  # "global" (FPFH + RANSAC + ICP) | "overlap" (found overlapping under the graph's poses)
    status: EdgeStatus  # "kept" | "rejected" | "failed" (the registration itself was not trusted)
    reason: str
    fitness: float
    inlier_rmse: float
    overlap: float
    T_target_source: Transform | None  # the pairwise measurement (file frames); None for "overlap" pairs
    information: NDArray | None = None
    residual_deg: float | None = None  # disagreement with the optimized graph
    residual: float | None = None
    final_fitness: float | None = None  # after the multi-view refinement, at the finest level
    final_rmse: float | None = None
    final_plane_rmse_ratio: float | None = None  # point-to-plane RMSE / inlier distance there

    def __post_init__(self) -> None:
        check_literal("kind", self.kind, EdgeKind)
        check_literal("status", self.status, EdgeStatus)

    def to_dict(self) -> dict:
        d = {
            k: getattr(self, k)
            for k in (
                "source",
                "target",
                "kind",
                "status",
                "reason",
                "fitness",
                "inlier_rmse",
                "overlap",
                "residual_deg",
                "residual",
                "final_fitness",
                "final_rmse",
                "final_plane_rmse_ratio",
            )
        }
        d["T_target_source"] = None if self.T_target_source is None else np.asarray(self.T_target_source).tolist()
        d["information"] = None if self.information is None else np.asarray(self.information).tolist()
        return jsonable(d)


@dataclass(frozen=True, eq=False)
class StitchResult:
    """Outcome of a stitch. ``poses`` holds ``T_world_scan`` (file units) for every placed scan;
    ``status`` is "ok" (every usable input placed), "partial" (some left out, see ``scans``) or
    "failed" (fewer than two scans could be placed together). ``warnings`` are the notes a user
    should read (also in ``diagnostics["warnings"]``)."""

    status: StitchStatus
    reason: str
    world: str | None
    poses: dict[str, Transform]
    scans: tuple[ScanReport, ...]
    edges: tuple[StitchEdge, ...]
    voxel_size: float
    finest_voxel: float
    multiview: MultiviewReport | None
    mesh: Mesh | None
    merged_points: NDArray | None
    merged_normals: NDArray | None
    timings: dict
    warnings: tuple[str, ...] = ()
    similarity: dict | None = None
    repair: dict | None = None  # the mesh's repair / decimation (scanqc.registration.mesh.watertight), when asked

    def __post_init__(self) -> None:
        check_literal("status", self.status, StitchStatus)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def diagnostics(self) -> dict:
        out: dict = {"warnings": list(self.warnings)}
        if self.similarity is not None:
            out["similarity"] = self.similarity
        return out

    def to_dict(self) -> dict:
        return jsonable(
            {
                "status": self.status,
                "reason": self.reason,
                "world": self.world,
                "poses": {k: np.asarray(T).tolist() for k, T in self.poses.items()},
                "scans": [s.to_dict() for s in self.scans],
                "edges": [e.to_dict() for e in self.edges],
                "voxel_size": self.voxel_size,
                "finest_voxel": self.finest_voxel,
                "multiview": None if self.multiview is None else asdict(self.multiview),
                "mesh": None
                if self.mesh is None
                else {
                    "method": self.mesh.name,
                    "vertices": len(self.mesh.vertices),
                    "triangles": len(self.mesh.faces),
                    "repair": self.repair,
                },
                "merged_points": None if self.merged_points is None else len(self.merged_points),
                "timings": self.timings,
                "diagnostics": self.diagnostics,
            }
        )
