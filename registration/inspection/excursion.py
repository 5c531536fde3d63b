"""The excursion limit: a part fails when a point, or a region larger than a size, lies beyond ``k``
times the band, whatever share of its points is within. A pass share alone can hide one large defect
(99 % within and one bump at twice the limit); commercial inspection suites offer the same rule."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError, Problem
from scanqc.registration.inspection.statistics import Tolerance, worst_regions


def check_limit(k: float | None, size: float | None) -> None:
    """Refuse a meaningless limit: ``k`` of at least 1 (beyond the band itself), a positive size, and a size
    only with a ``k``."""
    if k is not None and (not isinstance(k, (int, float)) or not np.isfinite(k) or not 1.0 <= k <= 1e6):
        raise ParameterError(f"max_excursion must be a number from 1 to 1e6 (times the band), got {k!r}")
    if size is not None:
        if k is None:
            raise ParameterError("excursion_size needs max_excursion (the multiple of the band it applies beyond)")
        if not isinstance(size, (int, float)) or not np.isfinite(size) or size <= 0:
            raise ParameterError(f"excursion_size must be a positive length, got {size!r}")


def beyond(tol: Tolerance, k: float) -> Tolerance:
    """The band ``k`` times as wide on each side (an unsigned band keeps its lower edge)."""
    return Tolerance(k * tol.upper, k * tol.lower if tol.lower < 0 else tol.lower)


def excursion(
    X: NDArray, dev: NDArray, tol: Tolerance, k: float, size: float | None, *, spacing: float
) -> Problem | None:
    """Why the part fails the limit (code ``excursion_limit``), or None when it holds. Without ``size`` any
    point beyond ``k`` times the band fails it; with one, only a region of such points (grouped within three
    point spacings) whose extent exceeds ``size``: its bounding box's largest side plus one spacing, the patch
    each point stands for (a lone point is one spacing across, not zero)."""
    wide = beyond(tol, k)
    out = (dev > wide.upper) | (dev < wide.lower)
    n = int(np.count_nonzero(out))
    if n == 0:
        return None
    worst = float(dev[out][np.argmax(np.abs(dev[out]))])
    edge = wide.upper if worst > 0 else wide.lower
    details = {"k": float(k), "points": n, "worst": worst, "limit": float(edge)}
    if size is None:
        return Problem(
            "excursion_limit",
            f"{n} point{'s' * (n != 1)} beyond {k:g} times the band (worst {worst:+.4g}, limit {edge:+.4g})",
            details,
        )
    regions = worst_regions(X, dev, wide, radius=3 * spacing, min_points=1, most=1_000_000)
    across = [max(g.size) + spacing for g in regions]
    big = [a for a in across if a > size]
    if not big:
        return None
    details |= {"size": float(size), "regions": len(big), "largest": float(max(big))}
    return Problem(
        "excursion_limit",
        f"{len(big)} region{'s' * (len(big) != 1)} beyond {k:g} times the band larger than {size:g} "
        f"(largest {max(big):.4g} across, worst {worst:+.4g}, limit {edge:+.4g})",
        details,
    )
