"""Typed responses of the REST API (they are its OpenAPI schema): the job object and its summaries,
listings, batches, health. Summaries name the fields clients read and keep every other field of
the CLI's ``--json`` object (additional properties)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

JobStatus = Literal["queued", "running", "done", "failed"]
JobKind = Literal["inspection", "alignment", "stitch", "batch", "rgbd", "comparison", "odometry"]
Matrix = list[list[float]]


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class Stats(_Open):
    n: int
    mean: float | None = None
    std: float | None = None
    rms: float | None = None
    min: float | None = None
    max: float | None = None
    p05: float | None = None
    p50: float | None = None
    p95: float | None = None
    within_tolerance_pct: float | None = None
    above_pct: float | None = None
    below_pct: float | None = None


class Band(BaseModel):
    upper: float
    lower: float


class Region(_Open):
    kind: str
    center: list[float]
    n_points: int
    max_deviation: float


class FeatureItem(_Open):
    """One measured B-rep feature of a STEP part (see the README's feature inspection)."""

    id: str
    type: str
    faces: list[int]
    n_points: int
    nominal: dict[str, Any]
    measured: dict[str, Any] | None = None


class GdtItem(_Open):
    """One PMI tolerance (or toleranced size) judged on the scan."""

    name: str
    kind: str
    features: list[str]
    measured: float | None = None
    uncertainty: float | None = None
    verdict: Literal["pass", "fail", "not proven", "not evaluated"]
    reason: str = ""


class InspectionSummary(_Open):
    """The ``scanqc inspect --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    verdict: Literal["pass", "fail"] | None = None
    T_cad_scan: Matrix
    stats: Stats | None = None
    tolerance: Band
    pass_pct: float
    regions: list[Region] = Field(default_factory=list)
    features: list[FeatureItem] = Field(default_factory=list)
    gdt: list[GdtItem] = Field(default_factory=list)
    dimensions: list[GdtItem] = Field(default_factory=list)


class AlignmentSummary(_Open):
    """The ``scanqc align --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    T_target_source: Matrix
    fitness: float
    inlier_rmse: float | None = None
    overlap: float
    voxel_size: float
    timings: dict[str, float]


class ScanSummary(_Open):
    name: str
    status: Literal["placed", "unplaced", "duplicate", "unreadable"]
    reason: str
    T_world_scan: Matrix | None = None


class StitchSummary(_Open):
    """The ``scanqc stitch --json`` object."""

    status: Literal["ok", "partial", "failed"]
    reason: str
    world: str | None = None
    poses: dict[str, Matrix]
    scans: list[ScanSummary]
    edges: list[dict]


class _Job(BaseModel):
    id: str
    kind: JobKind
    status: JobStatus
    progress: float = Field(description="0..1 of the whole job")
    stage: str | None = None
    error: str | None = Field(None, description="why the job failed, or why its result cannot be trusted")
    verdict: Literal["pass", "fail"] | None = None
    created: float
    updated: float


class JobBrief(_Job):
    """A job in a listing (no result)."""


class InspectionJob(_Job):
    result: InspectionSummary | None = None


class AlignmentJob(_Job):
    result: AlignmentSummary | None = None


class StitchJob(_Job):
    result: StitchSummary | None = None


class RgbdSummary(_Open):
    """The ``scanqc rgbd --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    poses: list[Matrix | None] = Field(description="camera-to-world per frame (the first the identity; null: left out)")
    keyframes: list[int]
    loop_closures: list[list[int]]


class RgbdJob(_Job):
    result: RgbdSummary | None = None


class ComparisonSummary(_Open):
    """The ``scanqc compare --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    method: Literal["c2c", "c2m", "m3c2"]
    parameters: dict
    stats: dict | None = None
    significant_pct: float | None = None
    regions: list[dict]


class ComparisonJob(_Job):
    result: ComparisonSummary | None = None


class OdometrySummary(_Open):
    """The ``scanqc odometry --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    frames: int
    flagged: dict[str, str]
    skipped: dict[str, str]
    keyframes: list[int]
    loop_closures: list[dict]
    deskewed_frames: int


class OdometryJob(_Job):
    result: OdometrySummary | None = None


class JobList(BaseModel):
    items: list[JobBrief]
    total: int
    limit: int
    offset: int


class Created(BaseModel):
    id: str


class BatchCreated(BaseModel):
    id: str
    jobs: list[str]


class Batch(BaseModel):
    id: str
    status: Literal["running", "done", "failed"]
    jobs: list[JobBrief]
    progress: float
    verdicts: dict[str, int]


class Deleted(BaseModel):
    id: str
    deleted: bool


class Pool(BaseModel):
    workers: int
    state: Literal["ok", "broken"]
    replaced: int = Field(description="how often a broken worker pool was replaced since the server started")
    last_loss: str | None = None
    engine: Literal["local", "ray"] = Field(
        "local", description="where the jobs run: local worker processes or a Ray cluster"
    )


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    version: str
    pool: Pool
