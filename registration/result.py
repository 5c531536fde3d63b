"""Frozen results that carry their own diagnostics, and their JSON form."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal, get_args

import numpy as np

from scanqc.registration.errors import ParameterError, Problem
from scanqc.registration.icp import LevelReport
from scanqc.registration.pairwise.global_stage import GlobalResult
from scanqc.registration.transforms import Transform

# Every status and verdict a result can carry, stated once (the front ends read these names).
PairStatus = Literal["ok", "failed"]  # a registration or an inspection: trusted, or not (with the reason)
Verdict = Literal["pass", "fail"]  # an inspected part: within its tolerance share, or rejected
StitchStatus = Literal["ok", "partial", "failed"]  # every usable scan placed / some left out / fewer than two
ScanStatus = Literal["placed", "unplaced", "duplicate", "unreadable"]
EdgeStatus = Literal["kept", "rejected", "failed"]
EdgeKind = Literal["global", "overlap"]


def check_literal(name: str, value, kind) -> None:
    """Refuse a status outside its Literal (a typo would otherwise reach the front ends)."""
    if value not in get_args(kind):
        raise ParameterError(f"{name} must be one of {', '.join(get_args(kind))}, got {value!r}")


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """Outcome of a pairwise registration.

    T_target_source : (4, 4) float64, maps source points into the target frame (file units)
    status : "ok" or "failed"; reason says why (also for "ok": what was checked)
    fitness : share of source points with a target point within ``inlier_distance`` (finest level)
    overlap : share of target points with a source point within ``inlier_distance``
    inlier_rmse : RMS distance of those source inliers
    """

    status: PairStatus
    reason: str
    T_target_source: Transform
    fitness: float
    inlier_rmse: float
    overlap: float
    inlier_distance: float
    voxel_size: float
    method: str
    icp_levels: tuple[LevelReport, ...]
    global_stage: GlobalResult | None
    timings: dict
    diagnostics: dict = field(default_factory=dict)
    global_method: str = "ransac"
    runner_up: Transform | None = None  # the other pose refined to the finest level, when one came close and differed
    problems: tuple[Problem, ...] = ()  # why it is not trusted (coded: scanqc.registration.errors.CODES)

    def __post_init__(self) -> None:
        check_literal("status", self.status, PairStatus)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def iterations(self) -> tuple[int, ...]:
        return tuple(lv.iterations for lv in self.icp_levels)

    def to_dict(self) -> dict:
        """JSON-ready dict (the CLI's ``--json`` object)."""
        g = self.global_stage
        out = {
            "status": self.status,
            "reason": self.reason,
            "problems": [p.to_dict() for p in self.problems],
            "T_target_source": np.asarray(self.T_target_source).tolist(),
            "fitness": self.fitness,
            "inlier_rmse": self.inlier_rmse,
            "overlap": self.overlap,
            "inlier_distance": self.inlier_distance,
            "voxel_size": self.voxel_size,
            "method": self.method,
            "iterations": list(self.iterations),
            "icp_levels": [asdict(lv) for lv in self.icp_levels],
            "global": None
            if g is None
            else {
                "hypotheses": [
                    {
                        "seed": h.seed,
                        "voxel": h.voxel,
                        "score": h.score,
                        "fitness": h.fitness,
                        "inlier_rmse": h.inlier_rmse,
                        "ransac_fitness": h.ransac_fitness,
                        "feature_inliers": h.feature_inliers,
                    }
                    for h in g.hypotheses
                ],
                "distinct_poses": g.distinct,
                "runner_up_ratio": g.runner_up_ratio,
                "method": self.global_method,
                "certificate": None if g.certificate is None else g.certificate.to_dict(),
                "runner_up_T_target_source": None if self.runner_up is None else np.asarray(self.runner_up).tolist(),
            },
            "timings": dict(self.timings),
            "diagnostics": self.diagnostics,
        }
        return jsonable(out)  # JSON has no infinity: an RMSE over zero inliers is null (the reason says why)


def jsonable(x):
    """Plain-JSON version of results: arrays to lists, numpy scalars to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x
