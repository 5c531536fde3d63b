"""Length units: factors, and detection of a scan/CAD unit mismatch from their extents.
Nothing is ever rescaled silently: callers pass units explicitly or get told."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError, ParameterError, SizeMismatch, UnitsMismatch

TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4, "in": 25.4, "ft": 304.8, "um": 0.001}


def factor(from_unit: str, to_unit: str) -> float:
    """Multiply lengths in ``from_unit`` by this to get ``to_unit``."""
    for u in (from_unit, to_unit):
        if u not in TO_MM:
            raise ParameterError(f"unknown unit {u!r}; use one of {', '.join(sorted(TO_MM))}")
    return TO_MM[from_unit] / TO_MM[to_unit]


def diagonal(points) -> float:
    """The robust bounding box's diagonal (:func:`extent`)."""
    return float(np.linalg.norm(extent(points)))


def check_scale(scan_points, cad_vertices, *, scan_name: str = "scan", cad_name: str = "CAD") -> dict:
    """Compare the scan's extent with the CAD's. A scan sees all or part of the part, so its
    diagonal is 0.15x-1.5x the CAD's; anything else is reported, with the unit pair that would
    explain it (mm vs inch is 25.4x, mm vs m 1000x, inch vs m 39.37x). Raises InputError on a
    mismatch: the user must say the units (``scan_units`` / ``cad_units``)."""
    ds, dc = diagonal(scan_points), diagonal(cad_vertices)
    if dc <= 0 or ds <= 0:
        raise InputError("scan or CAD has no extent")
    r = ds / dc
    info = {"scan_diagonal": ds, "cad_diagonal": dc, "ratio": r}
    if 0.15 <= r <= 1.5:
        return info
    best = None
    # the units scans and CAD come in most often first; cm, ft and um only when those explain nothing
    for units in (("mm", "m", "inch"), tuple(u for u in TO_MM if u != "in")):
        for a in units:
            for b in units:
                k = TO_MM[b] / TO_MM[a]  # a length written in unit a is k times its number in unit b
                if (
                    a != b
                    and 0.15 <= r / k <= 1.5
                    and (best is None or abs(np.log(r / k / 0.6)) < abs(np.log(best[2] / 0.6)))
                ):
                    best = (a, b, r / k)
        if best is not None:
            break
    if best is not None:
        hint = f"the scan looks like it is in {best[0]} and the CAD in {best[1]}"
    else:
        hint = "no unit pair explains it"
    raise UnitsMismatch(
        f"units mismatch: {scan_name} spans {ds:.4g} but {cad_name} spans {dc:.4g} ({r:.3g}x); {hint}. "
        "State the scan's and the CAD's units (mm, cm, m, inch, ft, um)."
    )


# A stated unit is trusted unless the scan then spans under 5 % or over 3x the CAD's diagonal: the global alignment
# works on about 2,500 voxels of the CAD, a scan under 5 % of its size is a couple of voxels across
STATED_RATIO = (0.05, 3.0)


def check_stated(
    scan_points, cad_vertices, scan_unit: str, cad_unit: str, *, scan_name: str = "scan", cad_name: str = "CAD"
) -> dict:
    """A scan to be aligned whose units were stated (``scan_points`` already converted to ``cad_unit``) is
    trusted over a wide range of sizes (``STATED_RATIO``: a scan of one face is legitimate), but not one too
    small or too large to be aligned to the part at all: a wrong stated unit (mm for inch, m for mm) would
    otherwise end deep in the alignment as "too few points". Raises UnitsMismatch naming the unit that
    would fit. (With a known pose no size is refused: a patch of a large part can be inspected.)"""
    ds, dc = diagonal(scan_points), diagonal(cad_vertices)
    if dc <= 0 or ds <= 0:
        raise InputError("scan or CAD has no extent")
    r = ds / dc
    info = {"scan_diagonal": ds, "cad_diagonal": dc, "ratio": r}
    if STATED_RATIO[0] <= r <= STATED_RATIO[1]:
        return info
    hint = ""
    for units in (("mm", "inch", "m"), ("cm", "ft", "um")):  # the common ones first, as check_scale
        fits = [
            (u, r * factor(u, scan_unit)) for u in units if u != scan_unit and 0.15 <= r * factor(u, scan_unit) <= 1.5
        ]
        if fits:
            u, q = min(fits, key=lambda f: abs(np.log(f[1] / 0.6)))
            hint = f"in {u} it would span {q:.2f}x the CAD"
            break
    if not hint:  # the units were stated and none would fit: not a unit's mistake
        raise SizeMismatch(
            f"not this part: {scan_name}, in {scan_unit} as stated, spans {ds:.4g} {cad_unit} but {cad_name} spans "
            f"{dc:.4g} {cad_unit} ({r:.3g}x), and no other unit would make it fit: is it a scan of another part?"
        )
    raise UnitsMismatch(
        f"units mismatch: {scan_name}, in {scan_unit} as stated, spans {ds:.4g} {cad_unit} but {cad_name} spans "
        f"{dc:.4g} {cad_unit} ({r:.3g}x): no view of this part is that size; {hint}. Check the stated units."
    )


def extent(points: NDArray) -> NDArray[np.float64]:
    """Axis-aligned extent (dx, dy, dz) of the robust bounding box (0.1 %-99.9 % quantiles; over a
    regular subset of 200,000 points for larger clouds, which estimates them to well under 1 %)."""
    P = np.asarray(points)
    P = P[:: len(P) // 200_000 + 1] if len(P) > 200_000 else P
    lo, hi = np.quantile(P, [0.001, 0.999], axis=0) if len(P) > 1000 else (P.min(0), P.max(0))
    return np.asarray(hi - lo, dtype=np.float64)
