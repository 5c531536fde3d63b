"""Typed, frozen, validated configuration. All lengths derive from ``voxel_size``."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from scanqc.registration.errors import ParameterError

METHODS = ("point_to_plane", "point_to_point", "gicp", "colored", "ndt")
KERNELS = ("none", "huber", "tukey")
GLOBALS = ("ransac", "fgr", "certified")
# the inspection's global alignment runs on at most this many scan points (a seeded subset: the coarse
# pose does not need ten million; the surface fit and the deviations then use the scan as it is)
ALIGN_POINTS = 300_000
# An inspection's first fit leaving more than 3 % of the scan off the CAD surface (a scan of one side matched on a
# large face, a fixture in the scan, a badly deformed part) searches more start poses before it trusts the fit
RECHECK_INLIERS = 0.97
RECHECK_NOISE = 3.0  # ... or whose residuals' robust sigma is over this many times the scan's own noise (its roughness)
FIT_STOP = (
    1e-6,
    1e-4,
)  # the inspection's surface fit stops below this step: translation (share of the extent), rotation (deg)


def _positive(name: str, v, *, allow_none: bool = False, upper: float = math.inf) -> None:
    if v is None and allow_none:
        return
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not 0 < v <= upper:
        raise ParameterError(f"{name} must be a finite number in (0, {upper:g}], got {v!r}")


def _check(config, *, ints=(), positives=()) -> None:
    """Table-driven checks: ``ints`` as (name, lo, hi), ``positives`` as (name, upper, allow_none)."""
    for name, lo, hi in ints:
        v = getattr(config, name)
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            raise ParameterError(f"{name} must be an int in [{lo}, {hi}], got {v!r}")
    for name, upper, allow_none in positives:
        _positive(name, getattr(config, name), upper=upper, allow_none=allow_none)


@dataclass(frozen=True)
class IcpLevel:
    """One level of coarse-to-fine ICP.

    voxel : grid size the clouds are downsampled to at this level (file units)
    max_correspondence_distance : pairs farther apart are ignored (default: 2 x voxel)
    max_iterations : iteration cap for this level
    max_source_points : the source is randomly thinned to this many points at this level
        (seeded; ICP precision depends little on more); None = all
    """

    voxel: float
    max_correspondence_distance: float | None = None
    max_iterations: int = 30
    max_source_points: int | None = 5000

    def __post_init__(self) -> None:
        _positive("IcpLevel.voxel", self.voxel)
        if self.max_source_points is not None and (
            not isinstance(self.max_source_points, int) or self.max_source_points < 100
        ):
            raise ParameterError(
                f"IcpLevel.max_source_points must be an int >= 100 or None, got {self.max_source_points!r}"
            )
        _positive("IcpLevel.max_correspondence_distance", self.max_correspondence_distance, allow_none=True)
        if not isinstance(self.max_iterations, int) or not 1 <= self.max_iterations <= 10000:
            raise ParameterError(f"IcpLevel.max_iterations must be an int in [1, 10000], got {self.max_iterations!r}")

    @property
    def distance(self) -> float:
        return self.max_correspondence_distance or 2.0 * self.voxel


@dataclass(frozen=True)
class Convergence:
    """When one ICP level stops. The first criterion met is reported as the reason.

    relative_fitness / relative_rmse : relative change between iterations below these -> "relative_change"
    translation : increment below ``translation x voxel`` and rotation below ``rotation_deg`` -> "transform_change"
    """

    relative_fitness: float = 1e-5
    relative_rmse: float = 1e-5
    translation: float = 5e-3
    rotation_deg: float = 5e-3


@dataclass(frozen=True)
class AlignConfig:
    """Everything that shapes a pairwise registration. Defaults need no tuning.

    voxel_size : global-stage voxel; None = chosen from the measured point spacing
    method : fine ICP objective
    global_method : the start pose: "ransac" (FPFH + RANSAC), "fgr" (Fast Global Registration on
        the same FPFH matches) or "certified" (pairwise-consistency maximum clique, then truncated
        least squares, with the bound it proves; refused when it proves none)
    kernel : robust kernel of the fine ICP ("tukey" ignores gross outliers, "huber" down-weights)
    hypotheses : at most this many independent seeded RANSAC runs; stop once
        ``agreeing_hypotheses`` runs agree on the best pose
    trim : keep only this fraction of the best correspondences (trimmed ICP for partial overlap)
    levels : explicit coarse-to-fine ICP levels; None = derived from the voxel size
    """

    voxel_size: float | None = None
    method: str = "point_to_plane"
    global_method: str = "ransac"
    kernel: str = "tukey"
    trim: float | None = None
    levels: tuple[IcpLevel, ...] | None = None
    convergence: Convergence = field(default_factory=Convergence)
    # global stage: FPFH + RANSAC at the automatic voxel (radii in voxels)
    target_points: int = 1500
    normal_radius_factor: float = 2.0
    fpfh_radius_factor: float = 5.0
    ransac_distance_factor: float = 1.5
    ransac_max_iterations: int = 25_000
    ransac_confidence: float = 0.95
    # independent hypotheses, and outlier removal before the features
    hypotheses: int = 4
    agreeing_hypotheses: int = 2
    remove_outliers: bool = True
    # trust thresholds (judged at the finest level)
    min_fitness: float = 0.15
    max_plane_rmse_ratio: float = 0.4
    ambiguity_ratio: float = 0.9

    def __post_init__(self) -> None:
        _positive("voxel_size", self.voxel_size, allow_none=True)
        if self.method not in METHODS:
            raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.global_method not in GLOBALS:
            raise ParameterError(f"global_method must be one of {', '.join(GLOBALS)}, got {self.global_method!r}")
        if self.kernel not in KERNELS:
            raise ParameterError(f"kernel must be one of {', '.join(KERNELS)}, got {self.kernel!r}")
        if self.trim is not None:
            _positive("trim", self.trim, upper=1.0)
            if self.trim < 0.1:
                raise ParameterError(f"trim must be in [0.1, 1] (the kept fraction), got {self.trim!r}")
        if self.levels is not None:
            levels = tuple(self.levels)
            if not levels or not all(isinstance(lv, IcpLevel) for lv in levels):
                raise ParameterError("levels must be a non-empty tuple of IcpLevel")
            object.__setattr__(self, "levels", levels)
        _check(
            self,
            ints=(("hypotheses", 1, 64), ("target_points", 200, 200_000), ("ransac_max_iterations", 1, 10**9)),
            positives=(
                ("normal_radius_factor", 100.0, False),
                ("fpfh_radius_factor", 100.0, False),
                ("ransac_distance_factor", 100.0, False),
                ("ransac_confidence", 1.0, False),
                ("min_fitness", 1.0, False),
                ("max_plane_rmse_ratio", 1.0, False),
                ("ambiguity_ratio", 1.0, False),
            ),
        )
        if not isinstance(self.agreeing_hypotheses, int) or not 1 <= self.agreeing_hypotheses <= self.hypotheses:
            raise ParameterError(
                f"agreeing_hypotheses must be an int in [1, hypotheses], got {self.agreeing_hypotheses!r}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


FUSIONS = ("tsdf", "poisson", "none")


@dataclass(frozen=True)
class StitchConfig:
    """Everything that shapes a multi-scan stitch. Defaults need no tuning.

    align : pairwise registration settings (its voxel, when None, is one automatic voxel for all scans)
    pair_hypotheses : RANSAC hypotheses per pair (the graph's cycle and residual checks, not a
        second hypothesis, catch a wrong pair here; pairwise ``align`` uses more)
    candidates_per_scan : each scan is registered globally against this many of its most similar
        scans (FPFH mutual-match share) before any other pair is tried
    max_attempts_per_scan : a scan that still connects to nothing is tried against at most this many
        of its most similar scans in all, then reported unplaced
    min_pair_overlap : after the pose graph, every placed pair whose overlap under the graph's poses
        (share of points within one global voxel) reaches this joins the multi-view ICP
    edge_prune_threshold : Open3D's line-process threshold for pruning loop closures
    max_edge_rotation_deg / max_edge_translation_factor : after optimization an edge whose measured
        relative pose disagrees with the graph by more than this (translation in finest voxels) is rejected
    multiview_iterations : joint multi-view ICP iterations at the finest level (over every overlapping pair)
    fusion : "tsdf", "poisson" or "none"
    fusion_voxel : TSDF voxel / Poisson resolution; None = 2x the median point spacing
    merge_voxel : merged.ply deduplication grid; None = the median point spacing
    watertight : repair the fused mesh into a closed 2-manifold (scanqc.registration.mesh.watertight: holes closed,
        non-manifold edges and vertices repaired, stray pieces dropped), checked on the result
    max_triangles : decimate the fused mesh to at most this many triangles (quadric edge collapse)
    """

    align: AlignConfig = field(default_factory=lambda: AlignConfig(target_points=1000))
    candidates_per_scan: int = 2
    pair_hypotheses: int = 1
    max_attempts_per_scan: int = 9
    # pose graph and multi-view refinement
    min_pair_overlap: float = 0.15
    edge_prune_threshold: float = 0.25
    max_edge_rotation_deg: float = 2.0
    max_edge_translation_factor: float = 4.0
    multiview_iterations: int = 15
    # fusion and the merged cloud
    fusion: str = "tsdf"
    fusion_voxel: float | None = None
    merge_voxel: float | None = None
    watertight: bool = False
    max_triangles: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.align, AlignConfig):
            raise ParameterError("align must be an AlignConfig")
        _check(
            self,
            ints=(
                ("candidates_per_scan", 1, 1000),
                ("pair_hypotheses", 1, 64),
                ("max_attempts_per_scan", 1, 100_000),
                ("multiview_iterations", 0, 1000),
            ),
            positives=(
                ("min_pair_overlap", 1.0, False),
                ("edge_prune_threshold", 1.0, False),
                ("max_edge_rotation_deg", 180.0, False),
                ("max_edge_translation_factor", 1000.0, False),
                ("fusion_voxel", math.inf, True),
                ("merge_voxel", math.inf, True),
            ),
        )
        if self.fusion not in FUSIONS:
            raise ParameterError(f"fusion must be one of {', '.join(FUSIONS)}, got {self.fusion!r}")
        if self.max_triangles is not None and (
            isinstance(self.max_triangles, bool)
            or not isinstance(self.max_triangles, int)
            or not 4 <= self.max_triangles <= 10**9
        ):
            raise ParameterError(f"max_triangles must be an integer in [4, 1e9], got {self.max_triangles!r}")
        if (self.watertight or self.max_triangles) and self.fusion == "none":
            raise ParameterError("watertight and max_triangles need a fused mesh (fusion tsdf or poisson, not none)")

    def to_dict(self) -> dict:
        return asdict(self)
