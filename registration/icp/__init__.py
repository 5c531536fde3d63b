"""ICP: the shared core (:mod:`.core`: correspondences, kernels, trimming, one Gauss-Newton step)
and the coarse-to-fine pairwise levels built on it (:mod:`.levels`).

May import: cloud/ (levels, neighbours), kernels/ and the library's root modules.
"""

from scanqc.registration.icp.core import (
    Pairs,
    Step,
    agreement,
    correspond,
    kernel_weights,
    plane_rows,
    plane_step,
    point_step,
    robust_scale,
    robust_step,
    solve_twist,
)
from scanqc.registration.icp.levels import REASONS, IcpResult, LevelReport, StopReason, refine_level, refine_levels

__all__ = [
    "Pairs",
    "Step",
    "agreement",
    "correspond",
    "kernel_weights",
    "plane_rows",
    "plane_step",
    "point_step",
    "robust_scale",
    "robust_step",
    "solve_twist",
    "REASONS",
    "IcpResult",
    "LevelReport",
    "StopReason",
    "refine_level",
    "refine_levels",
]
