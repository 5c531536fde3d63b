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

from scanqc.app.helptext import HELP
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


class OdometryRequest(_Model):
    """``scanqc odometry FRAMES --out DIR`` / ``POST /api/odometry``: a LiDAR sequence to a trajectory and a map."""

    voxel: float | None = Field(None, gt=0, le=1e6, description=HELP["odometry_voxel"])
    max_range: float = Field(100.0, gt=0, le=1e6, description=HELP["max_range"])
    min_range: float = Field(1.0, ge=0, le=1e6, description=HELP["min_range"])
    loop_closure: bool = Field(True, description=HELP["loop_closure"])
    deskew: bool = Field(True, description=HELP["deskew"])
    map_every: int = Field(5, ge=0, le=1_000_000, description=HELP["map_every"])

    @model_validator(mode="after")
    def _check(self):
        for name in ("voxel", "max_range", "min_range"):
            _finite(name, getattr(self, name))
        self.to_config()
        return self

    def to_config(self):
        from scanqc.registration.sequence.odometry import OdometryConfig

        return _library(
            lambda: OdometryConfig(
                voxel=self.voxel,
                max_range=self.max_range,
                min_range=self.min_range,
                loop_closure=self.loop_closure,
                deskew=self.deskew,
                map_every=self.map_every,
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
