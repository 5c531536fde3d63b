"""Scan-to-scan comparison's options and its frozen result: distances from a reference epoch (a scan or a
mesh) to a compared one, C2C, C2M or M3C2 (Lague et al. 2013: distances along local normals with a level of
detection), the regions of significant change, and ``failed`` with a reason where the epochs do not overlap."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError, Problem

COMPARE_METHODS = ("c2c", "c2m", "m3c2")
ALIGNS = ("none", "best-fit", "stable")
LOCAL_MODELS = ("none", "plane", "quadric")
STATISTICS = ("mean", "median")
ORIENTATIONS = ("up", "outward", "+x", "-x", "+y", "-y", "+z", "-z")
MAX_SCALES = 8
MIN_OVERLAP = 0.05  # below this share of compared points (core points) near the reference: no overlap


def _positive(name: str, v) -> None:
    if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and 0 < v <= 1e12):
        raise ParameterError(f"{name} must be a positive finite number, got {v!r}")


@dataclass(frozen=True)
class CompareConfig:
    """``normal_scales``: M3C2's normal diameters (several: the most planar chosen at each core point);
    ``projection_scale``: the cylinder's diameter; ``max_depth``: its half-length; ``core_spacing``: the
    reference thinned to this spacing for core points; ``registration_error``: added to the LoD (default: the
    alignment's residual when ScanQC aligned the epochs, else 0). ``max_distance``: C2C/C2M distances beyond
    it are none; ``threshold``: C2C/C2M |distances| beyond it are change (regions). Lengths in the files'
    unit; None: suggested from the data and said in the result's ``parameters``."""

    method: Literal["c2c", "c2m", "m3c2"] = "m3c2"
    normal_scales: tuple[float, ...] = ()
    projection_scale: float | None = None
    max_depth: float | None = None
    core_spacing: float | None = None
    registration_error: float | None = None
    statistic: Literal["mean", "median"] = "mean"
    orientation: str = "up"
    align: Literal["none", "best-fit", "stable"] = "none"
    max_distance: float | None = None
    local_model: Literal["none", "plane", "quadric"] = "none"
    neighbours: int = 12
    threshold: float | None = None
    region_min_points: int = 10

    def __post_init__(self) -> None:
        for name, allowed in (
            ("method", COMPARE_METHODS),
            ("align", ALIGNS),
            ("local_model", LOCAL_MODELS),
            ("statistic", STATISTICS),
            ("orientation", ORIENTATIONS),
        ):
            if getattr(self, name) not in allowed:
                raise ParameterError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if len(self.normal_scales) > MAX_SCALES:
            raise ParameterError(f"at most {MAX_SCALES} normal scales, got {len(self.normal_scales)}")
        for v in self.normal_scales:
            _positive("normal_scale", v)
        for name in ("projection_scale", "max_depth", "core_spacing", "max_distance", "threshold"):
            _positive(name, getattr(self, name))
        e = self.registration_error
        if e is not None and not (isinstance(e, (int, float)) and np.isfinite(e) and 0 <= e <= 1e12):
            raise ParameterError(f"registration_error must be a finite number >= 0, got {e!r}")
        if not (isinstance(self.neighbours, int) and 3 <= self.neighbours <= 200):
            raise ParameterError(f"neighbours must be an integer in [3, 200], got {self.neighbours!r}")
        if self.local_model == "quadric" and self.neighbours < 6:
            raise ParameterError("a quadric local model needs at least 6 neighbours")
        if not (isinstance(self.region_min_points, int) and 1 <= self.region_min_points <= 1_000_000):
            raise ParameterError(f"region_min_points must be an integer >= 1, got {self.region_min_points!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["normal_scales"] = list(self.normal_scales)
        return d


@dataclass(frozen=True)
class ChangeRegion:
    """A cluster of significant change: its core points' (or points') count, the area they cover, the mean
    and the extreme (signed, largest magnitude) distance, centre and bounding-box size."""

    label: str
    n_points: int
    area: float
    mean: float
    max: float
    center: tuple[float, float, float]
    size: tuple[float, float, float]

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "n_points": self.n_points,
            "area": self.area,
            "mean": self.mean,
            "max": self.max,
            "center": list(self.center),
            "size": list(self.size),
        }


@dataclass(frozen=True, eq=False)
class Comparison:
    """Per row (a compared point for C2C/C2M, a core point for M3C2): ``points``, ``distance`` (NaN: none),
    and for M3C2 ``lod``, ``significant``, ``n1``/``n2`` (points in the cylinder), ``s1``/``s2`` (their
    spreads) and ``normals``. ``parameters``: every value used, ``suggested`` naming those chosen from the data."""

    status: Literal["ok", "failed"]
    method: str
    reason: str = ""
    parameters: dict = field(default_factory=dict)
    points: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    distance: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    lod: NDArray[np.float64] | None = None
    significant: NDArray[np.bool_] | None = None
    n1: NDArray[np.int64] | None = None
    n2: NDArray[np.int64] | None = None
    s1: NDArray[np.float64] | None = None
    s2: NDArray[np.float64] | None = None
    normals: NDArray[np.float64] | None = None
    regions: tuple[ChangeRegion, ...] = ()
    T_reference_compared: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    alignment: dict | None = None
    problems: tuple[Problem, ...] = ()
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def significant_pct(self) -> float | None:
        """Share (%) of the rows with a distance that are significant change (None: no significance test)."""
        if self.significant is None:
            return None
        has = np.isfinite(self.distance)
        return float(100.0 * self.significant[has].sum() / has.sum()) if has.any() else None

    def stats(self) -> dict | None:
        d = self.distance[np.isfinite(self.distance)]
        if len(d) == 0:
            return None
        p05, p50, p95 = np.percentile(d, [5, 50, 95])
        return {
            "n": int(len(d)),
            "without": int(len(self.distance) - len(d)),
            "mean": float(d.mean()),
            "std": float(d.std()),
            "rms": float(np.sqrt(np.mean(d * d))),
            "min": float(d.min()),
            "max": float(d.max()),
            "p05": float(p05),
            "p50": float(p50),
            "p95": float(p95),
            "mean_abs": float(np.abs(d).mean()),
        }

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "reason": self.reason,
            "method": self.method,
            "parameters": dict(self.parameters),
            "stats": self.stats(),
            "significant_pct": self.significant_pct,
            "regions": [r.to_dict() for r in self.regions],
            "T_reference_compared": np.asarray(self.T_reference_compared).tolist(),
            "alignment": self.alignment,
            "problems": [p.to_dict() for p in self.problems],
            "timings": dict(self.timings),
        }
