"""One request model per job kind: what `scanqc align|inspect|stitch` take, what the REST API's
`POST /api/alignments|inspections|stitches|batches` take, what the UI and batch jobs build.

Each front end only adapts its own syntax (command-line options, multipart form fields, widgets)
to these models; validation, defaults and error text live here, delegated to the library's own
config checks, so the front ends cannot drift apart. Field names are the CLI's option names with
``-`` as ``_``; input files (scans, CAD, the ``init`` matrix) are read by the front end.
"""

from __future__ import annotations

import json
import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from scanqc.registration.config import FUSIONS, GLOBALS, KERNELS, METHODS
from scanqc.registration.units import TO_MM

Method = Literal[METHODS]  # type: ignore[valid-type]
GlobalMethod = Literal[GLOBALS]  # type: ignore[valid-type]
Kernel = Literal[KERNELS]  # type: ignore[valid-type]
Fusion = Literal[FUSIONS]  # type: ignore[valid-type]

UNITS = tuple(TO_MM)
Unit = Literal[UNITS]  # type: ignore[valid-type]
DecisionRule = Literal["simple", "iso14253"]
Matrix = list[list[float]]

HELP = {
    "voxel": "Global-stage voxel size in file units (default: from the point spacing).",
    "method": "Fine ICP objective: point_to_plane, point_to_point, gicp, colored (geometry and colour: clouds with "
    "colours, RGB-D frames), ndt (normal distributions: LiDAR-like data).",
    "global": "The start pose: ransac (FPFH + RANSAC), fgr (Fast Global Registration) or certified (a maximum "
    "clique of consistent matches, then truncated least squares with the bound it proves; refused when "
    "it proves none).",
    "kernel": "Robust kernel of the fine ICP.",
    "trim": "Trimmed ICP: keep this fraction (0.1-1) of the best pairs.",
    "seed": "Seed of the random choices (same inputs + seed = same answer).",
    "init": "Known 4x4 transform of the moving data into the fixed frame (text or JSON): skips the global stage.",
    "save_aligned": "Also write the source moved into the target frame.",
    "tolerance": "Symmetric band +/- T (CAD units).",
    "upper": "Upper limit of an asymmetric band.",
    "lower": "Lower limit of an asymmetric band (negative = inside).",
    "pass_pct": "Pass when at least this % of points is within tolerance.",
    "max_excursion": "Also fail when any point lies beyond K times the band (2: twice each limit), whatever the "
    "share within: a pass share alone can hide one large defect.",
    "excursion_size": "With --max-excursion: only a region beyond K times the band larger than this (CAD units, "
    "its largest extent) fails; isolated points do not.",
    "watertight": "Repair the fused mesh into a closed, manifold surface (pymeshlab: holes closed, non-manifold edges "
    "and vertices repaired, stray pieces dropped), checked on the result and said in summary.json.",
    "max_triangles": "Decimate the fused mesh to at most this many triangles (quadric edge collapse).",
    "repair_cad": "Repair a CAD mesh with holes before inspection (pymeshlab: holes closed, non-manifold parts "
    "repaired); said in the report. STEP parts need none.",
    "csv": "Write deviations.csv, one row per scan point (off: --no-csv; 10 M rows of text cost time and disk, and "
    "deviation.ply holds the same values).",
    "features": "Measure the STEP part's features and judge its GD&T (PMI); off: the deviation map only.",
    "align_to": "best-fit: the colour map after the best fit to the whole CAD; datums: after moving the scan onto "
    "the drawing's datum reference frame (a STEP part with PMI; the features are measured again there); "
    "rps: onto the --rps reference points.",
    "flexible": "Flexible part inspected in its free state: after the best fit, the nominal is bent toward the scan "
    "by a smooth field (an embedded deformation graph), so bending leaves the map and local defects stay; "
    "the bending taken out is reported.",
    "stiffness": "The flexible field's stiffness length, CAD units (default: a tenth of the part's diagonal): bends "
    "much wider than it are followed, defects much narrower stay.",
    "depth_scale": "Depth image units per metre (default: 1000 for the Redwood layout, 5000 for TUM's).",
    "rgbd_voxel": "TSDF voxel in metres (the odometry's ICP works at a few of them).",
    "keyframe_every": "A keyframe (pose-graph node, loop-closure candidate) every this many frames.",
    "form_filter": "Form values (flatness, cylindricity, sphericity) after a low-pass over this many neighbouring "
    "points, taking the scanner's per-point noise out of the zone (0: the raw zone of the scanned points).",
    "rps": "An RPS reference point (repeatable, with --align rps): x,y,z (along the CAD's normal there) or "
    "x,y,z,dx,dy,dz, CAD frame; together they must fix all six degrees of freedom (3-2-1).",
    "section": "A section (repeatable): z=12.5 (a plane normal to an axis) or px,py,pz,nx,ny,nz, in the CAD's "
    "frame and units; its cut of the scan and the nominal go into the report and section_N.csv.",
    "decision_rule": "simple: a value inside its limits passes; iso14253: it passes only when its expanded "
    "uncertainty (k=2) is inside too, fails only when outside by more, else 'not proven'.",
    "unsigned": "Report unsigned distances.",
    "standard": "How the drawing's sizes are measured: iso (ISO 14405-1 as read here: the least-squares size) or "
    "asme (ASME Y14.5: the actual mating envelope, the largest cylinder inside a hole, the smallest around a pin).",
    "size_method": "A size measured by a method of its own (repeatable): NAME=METHOD, e.g. 'diameter 1=two-point'; "
    "METHOD: least-squares, max-inscribed, min-circumscribed, two-point (ISO 14405-1 LP: the local size nearer a "
    "limit).",
    "shape": "The element: line, plane, circle (in its least-squares plane, as NIST fits it), sphere, cylinder, cone.",
    "fit_method": "least-squares (orthogonal distances, ASME B89.4.10), minimum-zone (Chebyshev: the narrowest "
    "zone holding the points), max-inscribed or min-circumscribed (a circle's, sphere's or cylinder's mating "
    "envelope).",
    "compare_method": "c2c: nearest-neighbour distance of every compared point to the reference cloud; c2m: the "
    "signed distance to a reference mesh (the inspection's); m3c2: distances along local normals at core points, "
    "with a level of detection (LoD95) and the significant change.",
    "normal_scale": "M3C2 normal diameter (repeatable: several scales, the most planar chosen at each core point; "
    "default: from the point spacing and roughness).",
    "projection_scale": "M3C2 projection cylinder's diameter (default: one holding about 30 points).",
    "max_depth": "M3C2 cylinder's half-length along the normal: the largest change it can find (default: from the "
    "scales).",
    "core_spacing": "M3C2 core points: the reference thinned to this spacing (default: half the projection scale).",
    "registration_error": "Registration error added to M3C2's level of detection (default: estimated from the data: "
    "the distances' robust spread that the noise does not explain).",
    "statistic": "M3C2 position of each epoch in a cylinder: mean (spread: standard deviation) or median (spread: "
    "interquartile range).",
    "orientation": "M3C2 normals' orientation: up (+z, for terrain), outward (away from the reference's centre, "
    "consistent over the surface: objects), or an axis.",
    "compare_align": "none: the epochs are in one frame already (surveys); best-fit: ScanQC's registration of the "
    "compared epoch onto the reference; stable: then ICP again on the areas that did not change only.",
    "max_distance": "C2C/C2M: distances beyond this are none (not counted).",
    "local_model": "C2C: distance to a least-squares plane or quadric through the reference's neighbours (less "
    "sampling noise) instead of to the nearest point.",
    "threshold": "C2C/C2M: |distance| beyond this is change, grouped into regions.",
    "scan_units": "Units of the scan: mm, cm, m, inch, ft, um.",
    "cad_units": "Units of the CAD: mm, cm, m, inch, ft, um (STEP declares its own).",
    "range": "Colour range +/- R of the deviation map (default: twice the band).",
    "part": "Part name or serial number, for the report.",
    "operator": "Who measured the part, for the report.",
    "instrument": "The scanner or instrument used, for the report.",
    "drawing_revision": "The drawing (CAD) revision inspected against, for the report.",
    "fuse": "Surface fusion of the posed scans.",
    "fusion_voxel": "TSDF voxel / Poisson resolution (default: 2x the point spacing).",
}


REPORT_FIELDS = ("part", "operator", "instrument", "drawing_revision")


def _finite(name: str, v):
    if v is not None and not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return v


def _library(fn):
    """Run the library's own config validation; its ParameterError becomes a validation error."""
    from scanqc.registration import ParameterError

    try:
        return fn()
    except ParameterError as exc:
        raise ValueError(str(exc)) from None


class _Model(BaseModel):
    # extra fields are ignored, not refused: a multipart form also carries the uploaded files
    model_config = ConfigDict(frozen=True, populate_by_name=True, defer_build=True)


class _Init(_Model):
    """The ``init`` matrix (the CLI reads it from ``--init FILE``, the API from the ``init`` upload)."""

    init: Matrix | None = Field(None, description=HELP["init"])

    @field_validator("init")
    @classmethod
    def _matrix(cls, v):
        if v is None:
            return v
        from scanqc.registration.transforms import as_transform

        return _library(lambda: as_transform(v, name="init")).tolist()

    def T_init(self):
        import numpy as np

        return None if self.init is None else np.asarray(self.init, dtype=np.float64)


def _seed():
    return Field(0, ge=0, le=2**31 - 1, description=HELP["seed"])


class AlignOptions(_Model):
    """The options of ``scanqc align SOURCE TARGET`` / ``POST /api/alignments`` (form fields)."""

    voxel: float | None = Field(None, description=HELP["voxel"])
    method: Method = Field("point_to_plane", description=HELP["method"])
    global_method: GlobalMethod = Field("ransac", alias="global", description=HELP["global"])
    kernel: Kernel = Field("tukey", description=HELP["kernel"])
    trim: float | None = Field(None, description=HELP["trim"])
    save_aligned: bool = Field(False, description=HELP["save_aligned"])
    seed: int = _seed()

    @model_validator(mode="after")
    def _check(self):
        _finite("voxel", self.voxel)
        _finite("trim", self.trim)
        self.to_config()
        return self

    def to_config(self):
        from scanqc.registration import AlignConfig

        return _library(
            lambda: AlignConfig(
                voxel_size=self.voxel,
                method=self.method,
                global_method=self.global_method,
                kernel=self.kernel,
                trim=self.trim,
            )
        )


class InspectOptions(_Model):
    """The options of ``scanqc inspect SCAN CAD`` / ``POST /api/inspections`` (and of every part of
    a batch), form fields in the API."""

    tolerance: float | None = Field(None, description=HELP["tolerance"])
    upper: float | None = Field(None, description=HELP["upper"])
    lower: float | None = Field(None, description=HELP["lower"])
    pass_pct: float = Field(99.5, description=HELP["pass_pct"])
    max_excursion: float | None = Field(None, description=HELP["max_excursion"])
    excursion_size: float | None = Field(None, description=HELP["excursion_size"])
    unsigned: bool = Field(False, description=HELP["unsigned"])
    scan_units: Unit | None = Field(None, description=HELP["scan_units"])
    cad_units: Unit | None = Field(None, description=HELP["cad_units"])
    range: float | None = Field(None, description=HELP["range"])
    seed: int = _seed()
    features: bool = Field(True, description=HELP["features"])
    decision_rule: DecisionRule = Field("simple", description=HELP["decision_rule"])
    standard: Literal["iso", "asme"] = Field("iso", description=HELP["standard"])
    size_method: list[str] | None = Field(None, max_length=200, description=HELP["size_method"])
    section: list[str] | None = Field(None, max_length=20, description=HELP["section"])
    align: Literal["best-fit", "datums", "rps"] = Field("best-fit", description=HELP["align_to"])
    rps: list[str] | None = Field(None, max_length=50, description=HELP["rps"])
    flexible: bool = Field(False, description=HELP["flexible"])
    stiffness: float | None = Field(None, description=HELP["stiffness"])
    form_filter: int = Field(16, ge=0, le=1000, description=HELP["form_filter"])
    csv: bool = Field(True, description=HELP["csv"])
    repair_cad: bool = Field(False, description=HELP["repair_cad"])
    # what the report says about the measurement (kept in summary.json)
    part: str | None = Field(None, max_length=200, description=HELP["part"])
    operator: str | None = Field(None, max_length=200, description=HELP["operator"])
    instrument: str | None = Field(None, max_length=200, description=HELP["instrument"])
    drawing_revision: str | None = Field(None, max_length=200, description=HELP["drawing_revision"])

    @model_validator(mode="after")
    def _check(self):
        for name in (
            "tolerance",
            "upper",
            "lower",
            "pass_pct",
            "range",
            "stiffness",
            "max_excursion",
            "excursion_size",
        ):
            _finite(name, getattr(self, name))
        if self.range is not None and not 0 < self.range <= 1e9:
            raise ValueError(f"range must be positive and at most 1e9, got {self.range!r}")
        self.to_config()
        return self

    def report_fields(self) -> dict:
        """The measurement's identification for the report (only what was given)."""
        return {k: getattr(self, k) for k in REPORT_FIELDS if getattr(self, k)}

    def tolerance_band(self):
        from scanqc.registration.inspection.statistics import Tolerance

        if self.tolerance is not None and (self.upper is not None or self.lower is not None):
            raise ValueError("give either tolerance or upper/lower, not both")
        if self.tolerance is not None:
            return _library(lambda: Tolerance.symmetric(self.tolerance))
        if self.upper is None:
            raise ValueError("a tolerance is required: tolerance T, or upper U [and lower L]")
        lower = self.lower if self.lower is not None else (0.0 if self.unsigned else -self.upper)
        return _library(lambda: Tolerance(self.upper, lower))

    def to_config(self):
        from scanqc.registration.inspection.config import InspectConfig

        tol = self.tolerance_band()
        return _library(
            lambda: InspectConfig(
                tol,
                pass_pct=self.pass_pct,
                signed=not self.unsigned,
                scan_units=self.scan_units,
                cad_units=self.cad_units,
                features=self.features,
                decision_rule=self.decision_rule,
                standard=self.standard,
                size_methods=tuple(self.size_method or ()),
                sections=tuple(self.section or ()),
                reference=self.align,
                rps=tuple(self.rps or ()),
                form_filter=self.form_filter,
                flexible=self.flexible,
                stiffness=self.stiffness,
                max_excursion=self.max_excursion,
                excursion_size=self.excursion_size,
            )
        )


class AlignRequest(AlignOptions, _Init):
    """A whole alignment request: the options and the ``init`` matrix."""


class InspectRequest(InspectOptions, _Init):
    """A whole inspection request: the options and the ``init`` matrix."""


class StitchRequest(_Model):
    """``scanqc stitch SCAN...`` / ``POST /api/stitches``."""

    fuse: Fusion = Field("tsdf", description=HELP["fuse"])
    voxel: float | None = Field(None, description=HELP["voxel"])
    method: Method = Field("point_to_plane", description=HELP["method"])
    global_method: GlobalMethod = Field("ransac", alias="global", description=HELP["global"])
    fusion_voxel: float | None = Field(None, description=HELP["fusion_voxel"])
    watertight: bool = Field(False, description=HELP["watertight"])
    max_triangles: int | None = Field(None, description=HELP["max_triangles"])
    seed: int = _seed()

    @model_validator(mode="after")
    def _check(self):
        _finite("voxel", self.voxel)
        _finite("fusion_voxel", self.fusion_voxel)
        self.to_config()
        return self

    def to_config(self):
        from dataclasses import replace

        from scanqc.registration import StitchConfig

        def build():
            base = StitchConfig()
            align = replace(base.align, voxel_size=self.voxel, method=self.method, global_method=self.global_method)
            return StitchConfig(
                align=align,
                fusion=self.fuse,
                fusion_voxel=self.fusion_voxel,
                watertight=self.watertight,
                max_triangles=self.max_triangles,
            )

        return _library(build)


class FitRequest(_Model):
    """``scanqc fit POINTS --shape S`` (and the library's :func:`scanqc.registration.fit_shape`)."""

    shape: Literal["line", "plane", "circle", "sphere", "cylinder", "cone"] = Field(..., description=HELP["shape"])
    method: Literal["least-squares", "minimum-zone", "max-inscribed", "min-circumscribed"] = Field(
        "least-squares", description=HELP["fit_method"]
    )

    @model_validator(mode="after")
    def _check(self):
        if self.method in ("max-inscribed", "min-circumscribed") and self.shape not in ("circle", "sphere", "cylinder"):
            raise ValueError(f"{self.method} applies to a circle, sphere or cylinder, not a {self.shape}")
        return self


class RgbdRequest(_Model):
    """``scanqc rgbd FOLDER --out DIR`` / ``POST /api/rgbd``: an RGB-D sequence to poses and a coloured mesh."""

    depth_scale: float | None = Field(None, gt=0, le=1e6, description=HELP["depth_scale"])
    voxel: float = Field(0.01, gt=0, le=10.0, description=HELP["rgbd_voxel"])
    keyframe_every: int = Field(5, ge=1, le=1000, description=HELP["keyframe_every"])

    @model_validator(mode="after")
    def _check(self):
        _finite("depth_scale", self.depth_scale)
        _finite("voxel", self.voxel)
        return self


class CompareRequest(_Model):
    """``scanqc compare REFERENCE COMPARED`` / ``POST /api/comparisons`` (core points: a file the front end reads)."""

    method: Literal["c2c", "c2m", "m3c2"] = Field("m3c2", description=HELP["compare_method"])
    normal_scale: list[float] | None = Field(None, max_length=8, description=HELP["normal_scale"])
    projection_scale: float | None = Field(None, description=HELP["projection_scale"])
    max_depth: float | None = Field(None, description=HELP["max_depth"])
    core_spacing: float | None = Field(None, description=HELP["core_spacing"])
    registration_error: float | None = Field(None, description=HELP["registration_error"])
    statistic: Literal["mean", "median"] = Field("mean", description=HELP["statistic"])
    orientation: Literal["up", "outward", "+x", "-x", "+y", "-y", "+z", "-z"] = Field(
        "up", description=HELP["orientation"]
    )
    align: Literal["none", "best-fit", "stable"] = Field("none", description=HELP["compare_align"])
    max_distance: float | None = Field(None, description=HELP["max_distance"])
    local_model: Literal["none", "plane", "quadric"] = Field("none", description=HELP["local_model"])
    threshold: float | None = Field(None, description=HELP["threshold"])
    seed: int = _seed()

    @model_validator(mode="after")
    def _check(self):
        for name in (
            "projection_scale",
            "max_depth",
            "core_spacing",
            "registration_error",
            "max_distance",
            "threshold",
        ):
            _finite(name, getattr(self, name))
        for v in self.normal_scale or ():
            _finite("normal_scale", v)
        if self.method != "c2c" and self.local_model != "none":
            raise ValueError("local_model is C2C's (c2m measures to the mesh itself, m3c2 fits its own planes)")
        self.to_config()
        return self

    def to_config(self):
        from scanqc.registration.inspection.comparison import CompareConfig

        return _library(
            lambda: CompareConfig(
                method=self.method,
                normal_scales=tuple(self.normal_scale or ()),
                projection_scale=self.projection_scale,
                max_depth=self.max_depth,
                core_spacing=self.core_spacing,
                registration_error=self.registration_error,
                statistic=self.statistic,
                orientation=self.orientation,
                align=self.align,
                max_distance=self.max_distance,
                local_model=self.local_model,
                threshold=self.threshold,
            )
        )


def problem(errors) -> str:
    """One line naming every invalid field and why (from pydantic's or FastAPI's error list): the
    text the CLI prints and the API answers."""
    parts = []
    for e in errors:
        msg = str(e.get("msg", "")).removeprefix("Value error, ")
        loc = ".".join(str(x) for x in e.get("loc", ()) if x not in ("body", "query"))
        parts.append(msg if not loc or msg.startswith(loc.split(".")[0]) else f"{loc}: {msg}")
    return "; ".join(parts)


def build(model: type[BaseModel], **fields):
    """The model from front-end values; a :class:`RequestError` with :func:`problem`'s text. A field
    the model does not have is a programming error (models ignore extra fields only for forms)."""
    unknown = set(fields) - set(model.model_fields)
    if unknown:
        raise TypeError(f"{model.__name__} has no field(s) {', '.join(sorted(unknown))}")
    try:
        return model(**fields)
    except ValidationError as exc:
        raise RequestError(problem(exc.errors())) from None


class RequestError(ValueError):
    """An invalid request (bad option or form field): exit 2 in the CLI, 422 in the API."""


def parse_matrix(text: str, *, name: str):
    """A 4x4 matrix from text (16 numbers, whitespace or commas) or JSON (nested list)."""
    import numpy as np

    try:
        t = text.strip()
        M = (
            np.asarray(json.loads(t), dtype=np.float64)
            if t.startswith("[")
            else np.loadtxt(t.replace(",", " ").splitlines())
        )
        return M.reshape(4, 4).tolist()
    except (ValueError, TypeError) as exc:
        raise RequestError(
            f"{name}: cannot read a 4x4 matrix ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
        ) from None
