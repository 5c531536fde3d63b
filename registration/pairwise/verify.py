"""The one trust rule. Pairwise alignment, stitching (tree edges, final per-pair confirmation) and
inspection all judge a pose with :func:`verify`, on figures measured by :func:`measure`.

A pose is trusted when, at the finest level with inlier distance ``tau``:

1. **overlap**: at least ``min_fitness`` of the source points lie within ``tau`` of the target;
2. **surfaces coincide**: the point-to-plane RMSE of those inliers is at most
   ``max_plane_rmse_ratio x tau``. Coinciding surfaces leave residuals at the noise level; surfaces
   that only cross spread them over the band (1/sqrt(3) = 0.58 of tau would be uniform);
3. **not marginal on both**: ``plane_ratio / max_plane_rmse_ratio + min_fitness / fitness`` at most
   MARGINAL (1.5). A wrong pose can scrape past each limit separately: on a 3DMatch pair a pose 136
   deg and 6 m off read fitness 0.181 (limit 0.15) with a plane ratio of 0.399 (limit 0.4), a sum of
   1.83; every true pose of bench/align.py sums to 1.03 or less (the low-overlap bunny pairs 0.6-1.0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.neighbors import nearest
from scanqc.registration.errors import Problem, messages
from scanqc.registration.transforms import Transform, apply, invert

MARGINAL = 1.5


@dataclass(frozen=True)
class Agreement:
    """How well two clouds agree under a pose, at inlier distance ``tau``.

    fitness : share of source points with a target point within tau
    overlap : share of target points with a source point within tau (NaN when not measured)
    rmse : RMS distance of the source inliers
    plane_rmse : RMS point-to-plane residual of the source inliers (target normals)
    """

    fitness: float
    overlap: float
    rmse: float
    plane_rmse: float
    tau: float

    @property
    def plane_ratio(self) -> float:
        return self.plane_rmse / self.tau if np.isfinite(self.plane_rmse) else float("inf")


@dataclass(frozen=True)
class Trust:
    """The judgement: ``trusted`` with the ``problems`` that prevent it (empty when trusted) and
    the figures it was judged on (``checks``, the JSON ``diagnostics.checks``)."""

    trusted: bool
    problems: tuple[Problem, ...]
    checks: dict = field(default_factory=dict)

    @property
    def reason(self) -> str:
        return messages(self.problems)

    @property
    def codes(self) -> tuple[str, ...]:
        return tuple(p.code for p in self.problems)


def plane_rmse(src: CloudLevel, tgt: CloudLevel, T_local: Transform, tau: float) -> float:
    """RMS point-to-plane residual of the inlier pairs: near the scan noise when the surfaces
    coincide, near tau/sqrt(3) when they merely cross inside the inlier band."""
    Sx = apply(T_local, src.points)
    d, j = nearest(tgt.tree, Sx, tau)
    return _plane_rmse(Sx, tgt, d, j)


def _plane_rmse(Sx: NDArray, tgt: CloudLevel, d: NDArray, j: NDArray) -> float:
    """plane_rmse on moved source points ``Sx`` whose nearest target points (``d``, ``j``) are found."""
    ok = np.isfinite(d)
    if not ok.any():
        return float("inf")
    r = np.einsum("ij,ij->i", Sx[ok] - tgt.points[j[ok]], tgt.normals[j[ok]])
    return float(np.sqrt(np.mean(r * r)))


def measure(
    src: CloudLevel, tgt: CloudLevel, T: Transform, tau: float, *, both_ways: bool = True, source_points=None
) -> Agreement:
    """Agreement of ``src`` moved by ``T`` with ``tgt`` (same frame after the move). ``source_points``
    measures a (thinned) subset of the source instead of all its points."""
    P = src.points if source_points is None else source_points
    Sx = apply(T, P)
    d_s, j_s = nearest(tgt.tree, Sx, tau)
    ins = np.isfinite(d_s)
    overlap = float("nan")
    if both_ways:
        d_t, _ = nearest(src.tree, apply(invert(T), tgt.points), tau)
        overlap = float(np.isfinite(d_t).mean())
    rmse = float(np.sqrt(np.mean(d_s[ins] ** 2))) if ins.any() else float("inf")
    return Agreement(
        fitness=float(ins.mean()), overlap=overlap, rmse=rmse, plane_rmse=_plane_rmse(Sx, tgt, d_s, j_s), tau=tau
    )


def verify(
    a: Agreement,
    *,
    min_fitness: float,
    max_plane_rmse_ratio: float | None,
    points: str = "source points",
    of: str = "the target",
    hint: str = "",
) -> Trust:
    """Judge an agreement by the trust rule (module docstring). ``max_plane_rmse_ratio=None`` judges
    the overlap alone (a fit whose kernel already bounds its residuals). ``points`` / ``of`` / ``hint``
    word the overlap problem for the caller's objects."""
    checks = {
        "fitness": a.fitness,
        "min_fitness": min_fitness,
        "overlap": a.overlap,
        "rmse_ratio": a.rmse / a.tau if np.isfinite(a.rmse) else float("inf"),
        "plane_rmse": a.plane_rmse,
        "plane_rmse_ratio": a.plane_ratio,
        "max_plane_rmse_ratio": max_plane_rmse_ratio,
    }
    problems: list[Problem] = []
    if a.fitness < min_fitness:
        problems.append(
            Problem(
                "low_overlap",
                f"low overlap: only {100 * a.fitness:.1f}% of {points} lie within {a.tau:.3g} of {of} "
                f"(need {100 * min_fitness:.0f}%){hint}",
                {"fitness": a.fitness, "min_fitness": min_fitness, "tau": a.tau},
            )
        )
    # (no inlier at all: the low overlap says it; an infinite residual ratio would only be jargon beside it)
    if max_plane_rmse_ratio is not None and np.isfinite(a.plane_ratio) and not a.plane_ratio <= max_plane_rmse_ratio:
        problems.append(
            Problem(
                "surfaces_cross",
                f"surfaces do not coincide: point-to-plane RMSE {a.plane_rmse:.3g} is {a.plane_ratio:.2f} of the "
                f"inlier distance (need under {max_plane_rmse_ratio:.2f}; {1 / np.sqrt(3):.2f} means random crossings)",
                {"plane_rmse_ratio": a.plane_ratio, "max_plane_rmse_ratio": max_plane_rmse_ratio},
            )
        )
    if not problems and max_plane_rmse_ratio is not None:
        margin = a.plane_ratio / max_plane_rmse_ratio + min_fitness / max(a.fitness, 1e-300)
        checks["marginal"] = margin
        if margin > MARGINAL:
            problems.append(
                Problem(
                    "marginal",
                    f"marginal on both counts: {100 * a.fitness:.1f}% overlap (need {100 * min_fitness:.0f}%) and "
                    f"point-to-plane RMSE {a.plane_ratio:.2f} of the inlier distance (need under "
                    f"{max_plane_rmse_ratio:.2f}): a pose that barely passes each check is not trusted",
                    {"margin": margin, "limit": MARGINAL},
                )
            )
    return Trust(trusted=not problems, problems=tuple(problems), checks=checks)
