"""A pairwise registration's frozen result: the pose, the figures it was judged on, the coded problems when
it cannot be trusted, the levels' reports and the global stage's hypotheses; and its JSON form."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from scanqc.registration.errors import Problem
from scanqc.registration.icp import LevelReport
from scanqc.registration.pairwise.global_stage import GlobalResult
from scanqc.registration.result import PairStatus, check_literal, jsonable
from scanqc.registration.transforms import Transform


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
