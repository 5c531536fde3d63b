"""Typed responses of the REST API (they are its OpenAPI schema): the job object and its summaries,
listings, batches, health. Summaries name the fields clients read and keep every other field of
the CLI's ``--json`` object (additional properties)."""

from __future__ import annotations

from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

JobStatus = Literal["queued", "running", "done", "failed"]
JobKind = Literal["inspection", "alignment", "stitch", "batch", "rgbd"]
Matrix = list[list[float]]


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class Stats(_Open):
    n: int
    mean: Optional[float] = None
    std: Optional[float] = None
    rms: Optional[float] = None
    min: Optional[float] = None
    max: Optional[float] = None
    p05: Optional[float] = None
    p50: Optional[float] = None
    p95: Optional[float] = None
    within_tolerance_pct: Optional[float] = None
    above_pct: Optional[float] = None
    below_pct: Optional[float] = None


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
    measured: Optional[dict[str, Any]] = None


class GdtItem(_Open):
    """One PMI tolerance (or toleranced size) judged on the scan."""

    name: str
    kind: str
    features: list[str]
    measured: Optional[float] = None
    uncertainty: Optional[float] = None
    verdict: Literal["pass", "fail", "not proven", "not evaluated"]
    reason: str = ""


class InspectionSummary(_Open):
    """The ``scanqc inspect --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    verdict: Optional[Literal["pass", "fail"]] = None
    T_cad_scan: Matrix
    stats: Optional[Stats] = None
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
    inlier_rmse: Optional[float] = None
    overlap: float
    voxel_size: float
    timings: dict[str, float]


class ScanSummary(_Open):
    name: str
    status: Literal["placed", "unplaced", "duplicate", "unreadable"]
    reason: str
    T_world_scan: Optional[Matrix] = None


class StitchSummary(_Open):
    """The ``scanqc stitch --json`` object."""

    status: Literal["ok", "partial", "failed"]
    reason: str
    world: Optional[str] = None
    poses: dict[str, Matrix]
    scans: list[ScanSummary]
    edges: list[dict]


class _Job(BaseModel):
    id: str
    kind: JobKind
    status: JobStatus
    progress: float = Field(description="0..1 of the whole job")
    stage: Optional[str] = None
    error: Optional[str] = Field(None, description="why the job failed, or why its result cannot be trusted")
    verdict: Optional[Literal["pass", "fail"]] = None
    created: float
    updated: float


class JobBrief(_Job):
    """A job in a listing (no result)."""


class InspectionJob(_Job):
    result: Optional[InspectionSummary] = None


class AlignmentJob(_Job):
    result: Optional[AlignmentSummary] = None


class StitchJob(_Job):
    result: Optional[StitchSummary] = None


class RgbdSummary(_Open):
    """The ``scanqc rgbd --json`` object."""

    status: Literal["ok", "failed"]
    reason: str
    poses: list[Optional[Matrix]] = Field(description="camera-to-world per frame (the first the identity; null: left out)")
    keyframes: list[int]
    loop_closures: list[list[int]]


class RgbdJob(_Job):
    result: Optional[RgbdSummary] = None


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
    last_loss: Optional[str] = None
    engine: Literal["local", "ray"] = Field("local", description="where the jobs run: local worker processes or a Ray cluster")


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    version: str
    pool: Pool
