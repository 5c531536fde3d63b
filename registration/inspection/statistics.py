"""Deviations judged: the tolerance band, their statistics (mean, spread, percentiles, the share within the
band, computed without sorting millions of values), and the worst regions out of tolerance."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError, ParameterError

MAX_BAND = 1e9  # CAD units: no part has a tolerance this wide; beyond it a value is a typo (or 1e308)


@dataclass(frozen=True)
class Tolerance:
    """Accepted band ``lower <= deviation <= upper`` (mesh units). ``Tolerance.symmetric(t)`` is +/- t."""

    upper: float
    lower: float

    def __post_init__(self) -> None:
        for name in ("upper", "lower"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ParameterError(f"tolerance {name} must be a finite number, got {v!r}")
            if abs(v) > MAX_BAND:
                raise ParameterError(f"tolerance {name} {v:g} is beyond {MAX_BAND:g} (CAD units): not a tolerance")
        if not self.lower < self.upper:
            raise ParameterError(f"tolerance lower ({self.lower}) must be below upper ({self.upper})")

    @classmethod
    def symmetric(cls, t: float) -> Tolerance:
        if not isinstance(t, (int, float)) or not np.isfinite(t) or t <= 0:
            raise ParameterError(f"tolerance must be a positive number, got {t!r}")
        if t > MAX_BAND:
            raise ParameterError(f"tolerance {t:g} is beyond {MAX_BAND:g} (CAD units): not a tolerance")
        return cls(float(t), -float(t))


@dataclass(frozen=True)
class DeviationStats:
    """Summary of the deviations against a band (CAD units; percentages of all points)."""

    n: int
    # moments
    mean: float
    std: float
    rms: float
    # order statistics
    min: float
    max: float
    p05: float
    p50: float
    p95: float
    # against the band
    within_tolerance_pct: float
    above_pct: float
    below_pct: float
    sign_uncertain_pct: float = 0.0

    def to_dict(self) -> dict:
        return {f.name: (int if f.name == "n" else float)(getattr(self, f.name)) for f in fields(self)}


def statistics(dev: NDArray, tol: Tolerance, *, uncertain: NDArray | None = None) -> DeviationStats:
    """The deviations' summary: numpy's mean, std, RMS and percentiles, computed in passes over the
    array without full-size temporaries (scanqc.registration.kernels.order: ten million values in ~0.1 s, not ~0.5)."""
    from scanqc.registration.kernels.order import centred_squares, moments, percentiles

    d = np.ascontiguousarray(dev, dtype=np.float64).reshape(-1)
    if d.size == 0:
        raise InputError("no deviations to summarise (empty scan)")
    s, ss, lo, hi, above, below, nan = moments(d, float(tol.lower), float(tol.upper))
    if nan:
        raise InputError("the deviations hold NaN: no statistics can be trusted")
    n = d.size
    mean = s / n
    p05, p50, p95 = percentiles(d, [5, 50, 95], lo=lo, hi=hi)
    unc = 0.0 if uncertain is None else 100.0 * np.count_nonzero(uncertain) / n
    return DeviationStats(
        int(n),
        float(mean),
        float(np.sqrt(centred_squares(d, mean) / n)),
        float(np.sqrt(ss / n)),
        float(lo),
        float(hi),
        float(p05),
        float(p50),
        float(p95),
        100.0 * (n - above - below) / n,
        100.0 * above / n,
        100.0 * below / n,
        float(unc),
    )


@dataclass(frozen=True)
class Region:
    """A cluster of out-of-tolerance points."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]  # bounding-box extent
    n_points: int
    max_deviation: float  # the deviation of largest magnitude, signed
    mean_deviation: float
    kind: str  # "excess" (above the band) or "missing" (below)

    def to_dict(self) -> dict:
        return {
            "center": list(self.center),
            "size": list(self.size),
            "n_points": self.n_points,
            "max_deviation": self.max_deviation,
            "mean_deviation": self.mean_deviation,
            "kind": self.kind,
        }


def worst_regions(
    points: NDArray, dev: NDArray, tol: Tolerance, *, radius: float, min_points: int = 5, most: int = 10
) -> list[Region]:
    """Out-of-tolerance points grouped by proximity (``radius``) and by side of the band, largest
    |deviation| first."""
    from scanqc.registration.kernels.cluster import (
        radius_groups,
    )  # (SciPy's query_pairs and connected_components: the same groups)

    out: list[Region] = []
    for kind, mask in (("excess", dev > tol.upper), ("missing", dev < tol.lower)):
        idx = np.flatnonzero(mask)
        if len(idx) < min_points:
            continue
        if len(idx) > 200_000:  # keep the graph small: every other point still outlines the regions
            idx = idx[:: int(np.ceil(len(idx) / 200_000))]
        P = points[idx]
        ncomp, lab = radius_groups(P, radius)
        counts = np.bincount(lab, minlength=ncomp)
        members, ends = np.argsort(lab, kind="stable"), np.cumsum(counts)  # each component's points, in order
        for c in np.flatnonzero(counts >= min_points):  # (a mask per component was ncomp passes over the points)
            sel = members[ends[c] - counts[c] : ends[c]]
            Q, D = P[sel], dev[idx[sel]]
            k = int(np.argmax(np.abs(D)))
            out.append(
                Region(
                    tuple(Q.mean(0).tolist()),
                    tuple(np.ptp(Q, axis=0).tolist()),
                    int(counts[c]),
                    float(D[k]),
                    float(D.mean()),
                    kind,
                )
            )
    out.sort(key=lambda r: -abs(r.max_deviation))
    return out[:most]
