"""How a toleranced size is measured, by the standard the drawing follows (or a method named for it):

- ``least-squares`` (ISO 14405-1's GG; the ISO default here): the diameter of the least-squares cylinder;
- the actual mating envelope (ASME Y14.5's size; ISO's GX / GN): the largest cylinder inside a hole's points
  (``max-inscribed``), the smallest around a pin's or a boss's (``min-circumscribed``); for a width, the widest
  pair of parallel planes between a slot's two faces, the narrowest pair around a tab's (orientation free);
- ``two-point`` (ISO 14405-1's LP): the local sizes across the axis, each point against the point nearest its
  mirror through the axis (or, for a width, each point on one face against the nearest point across on the other); the
  size reported is whichever extreme lies nearer a limit, and its min and max are kept.

Every size names the method that gave it."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

STANDARDS = ("iso", "asme")
SIZE_METHODS = ("least-squares", "max-inscribed", "min-circumscribed", "two-point")


def default_method(standard: str, internal: bool | None) -> str:
    """ASME: the actual mating envelope (inscribed for a hole, circumscribed for a pin); ISO: least squares."""
    if standard == "asme":
        return "max-inscribed" if internal else "min-circumscribed"
    return "least-squares"


def envelope_diameter(P: NDArray, fit, method: str) -> tuple[float | None, str]:
    """The diameter of the inscribed or circumscribed cylinder of a feature's points started from its
    least-squares cylinder ``fit``, or (None, why)."""
    from scanqc.registration.fit.envelope import chebyshev

    lsq = {
        "point": np.asarray(fit.params["axis_point"], float),
        "direction": np.asarray(fit.params["axis_dir"], float),
        "radius": float(fit.params["diameter"]) / 2,
    }
    out = chebyshev(P, "cylinder", method, lsq)
    if isinstance(out, str):
        return None, out
    return float(out[0]["diameter"]), ""


def two_point_diameters(P: NDArray, fit) -> NDArray:
    """Local two-point diameters across the least-squares axis: each point against the scan point nearest its
    mirror image through the axis (at the same height), kept when that partner lies within two point spacings
    of the mirror; the size is the two points' distances from the axis added."""
    from scipy.spatial import cKDTree

    a = np.asarray(fit.params["axis_point"], float)
    d = np.asarray(fit.params["axis_dir"], float)
    d = d / np.linalg.norm(d)
    w = P - a
    h = w @ d
    radial = w - np.outer(h, d)
    rho = np.linalg.norm(radial, axis=1)
    tree = cKDTree(P)
    spacing = float(np.median(tree.query(P, k=2)[0][:, 1])) if len(P) > 1 else 0.0
    dist, j = tree.query(a + np.outer(h, d) - radial)  # each point's mirror through the axis
    ok = dist <= 2.0 * spacing + 1e-12
    return rho[ok] + rho[j[ok]]


def two_point_widths(A: NDArray, B: NDArray, normal: NDArray) -> NDArray:
    """Local two-point widths between two opposite faces' points: each point of ``A`` against the nearest
    point of ``B`` seen along the faces' common ``normal``, the distance along it."""
    from scipy.spatial import cKDTree

    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    e /= np.linalg.norm(e)
    f = np.cross(n, e)
    proj = lambda Q: np.column_stack([Q @ e, Q @ f])  # noqa: E731
    _, j = cKDTree(proj(B)).query(proj(A))
    return np.abs((B[j] - A) @ n)


def nearer_a_limit(values: NDArray, lo: float, hi: float) -> float:
    """The extreme of the local sizes that lies nearer a limit (or past it by more)."""
    vmin, vmax = float(values.min()), float(values.max())
    return vmax if (vmax - hi) >= (lo - vmin) else vmin


def measure_diameter(f, X: NDArray, method: str, lo: float, hi: float):
    """(diameter, its standard uncertainty, why not, (two-point min, max) or None) of a cylinder feature ``f``
    by ``method``. An envelope hangs on single points, so its uncertainty adds the points' scatter to the fit's."""
    fit, P = f.fit, X[f.points]
    local = two_point_diameters(P, fit)
    span = (float(local.min()), float(local.max())) if len(local) else None
    u_fit, sigma = float(fit.u["diameter"]), float(fit.sigma)
    if method == "least-squares":
        return float(fit.params["diameter"]), u_fit, "", span
    if method == "two-point":
        if not len(local):
            return None, None, "too few points around the axis for two-point sizes", span
        return nearer_a_limit(local, lo, hi), float(np.hypot(u_fit, sigma)), "", span
    value, why = envelope_diameter(P, fit, method)
    if value is None:
        return None, None, why, span
    return value, float(np.hypot(u_fit, sigma)), "", span


def envelope_width(A: NDArray, B: NDArray, normal: NDArray, method: str) -> tuple[float | None, str]:
    """The mating envelope of a width between two opposite faces' points, its orientation free: with n from A's
    face toward B's, ``max-inscribed`` is the widest pair of parallel planes with every point of A on or below
    the first and every point of B on or above the second (a slot's gauge block), ``min-circumscribed`` the
    narrowest with A on or above and B on or below (a tab's caliper). Exact: a linear programme in the planes'
    offsets and the normal's tilt, solved again about each optimum's normal until the tilt vanishes."""
    from scipy.optimize import linprog

    from scanqc.registration.fit.lsq import _basis

    n = np.asarray(normal, float) / np.linalg.norm(normal)
    if len(A) < 3 or len(B) < 3:
        return None, "too few points on a face for a mating envelope"
    c = 0.5 * (A.mean(axis=0) + B.mean(axis=0))
    A, B = A - c, B - c
    n = n if float((B.mean(axis=0) - A.mean(axis=0)) @ n) >= 0 else -n  # from A's face toward B's
    sign = 1.0 if method == "max-inscribed" else -1.0  # +: A below its plane, B above; -: the other way
    best: float | None = None
    for _ in range(30):
        e1, e2 = _basis(n)
        rows = np.r_[
            sign * np.c_[A @ e1, A @ e2, -np.ones(len(A)), np.zeros(len(A))],
            -sign * np.c_[B @ e1, B @ e2, np.zeros(len(B)), -np.ones(len(B))],
        ]
        rhs = np.r_[-sign * (A @ n), sign * (B @ n)]
        cost = sign * np.array([0.0, 0.0, 1.0, -1.0])  # maximise cB - cA (inscribed), minimise it (circumscribed)
        lp = linprog(cost, A_ub=rows, b_ub=rhs, bounds=[(-0.05, 0.05)] * 2 + [(None, None)] * 2, method="highs")
        if lp.status != 0:
            return None, f"the mating envelope's programme failed ({lp.message})"
        tilt = lp.x[:2]
        m = n + tilt[0] * e1 + tilt[1] * e2
        m /= np.linalg.norm(m)
        gap = float((B @ m).min() - (A @ m).max()) if sign > 0 else float((B @ m).max() - (A @ m).min())
        if best is not None and not (gap > best if sign > 0 else gap < best):
            break  # (the tilt's second-order lengthening undid the step: the optimum is where we are)
        best, n = gap, m
        if np.abs(tilt).max() < 1e-12:
            break
    if best is None or (sign > 0 and best <= 0):
        return None, "the faces' points leave no gap between them for an inscribed pair of planes"
    return best, ""
