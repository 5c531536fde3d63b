"""Each PMI item judged on the measured features: form, orientation, location, profile, runout,
and the toleranced sizes; with the decision rule (simple acceptance, or ISO 14253-1).

Values are in the CAD's frame and units. Orientation, location, profile and runout are evaluated
in the tolerance's own datum reference frame: the scan is moved so that its simulated datums lie
on the nominal ones (:mod:`scanqc.registration.gdt.datums`). A tolerance with a material modifier (M or L)
gets the bonus of its feature's measured size (least-squares diameter) from the size dimension on
the same faces. Anything that cannot be evaluated says why (``verdict`` "not evaluated").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit import lsq as fits
from scanqc.registration.fit import zone

U_K = 2.0  # coverage factor of the expanded uncertainty (about 95 %)


def decide(measured: float, u: float, upper: float, lower: float | None = None, *, rule: str = "simple") -> str:
    """ "pass", "fail" or (ISO 14253-1) "not proven" when the value +/- U straddles a limit."""
    U = U_K * u if rule == "iso14253" else 0.0
    lo = -np.inf if lower is None else lower
    if lo + U <= measured <= upper - U:
        return "pass"
    if measured > upper + U or measured < lo - U:
        return "fail"
    return "not proven" if rule == "iso14253" else ("pass" if lo <= measured <= upper else "fail")


def axis_ends(fit: fits.Fit, P: NDArray, T: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """The fitted axis moved by T, cut at the feature's extent: two end points and the direction."""
    p = T[:3, :3] @ fit.params["axis_point"] + T[:3, 3]
    d = T[:3, :3] @ fit.params["axis_dir"]
    t = (P @ T[:3, :3].T + T[:3, 3] - p) @ d
    return p + t.min() * d, p + t.max() * d, d


def moved(P: NDArray, T: NDArray) -> NDArray:
    return P @ T[:3, :3].T + T[:3, 3]


def _perp_len(v: NDArray, d: NDArray) -> float:
    d = d / np.linalg.norm(d)
    return float(np.linalg.norm(v - (v @ d) * d))


def circularity_of(P: NDArray, f: fits.Fit, *, sections: int = 5, min_points: int = 20) -> float | None:
    """Largest minimum-zone roundness over cross-sections normal to the fitted axis."""
    p, d = f.params.get("axis_point", f.params.get("apex", f.params.get("center"))), f.params.get("axis_dir")
    if d is None:
        d = np.array([0.0, 0.0, 1.0])
    u, v = fits._basis(d)
    t = (P - p) @ d
    edges = np.linspace(t.min(), t.max() + 1e-12, sections + 1)
    worst = None
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (t >= a) & (t < b)
        if sel.sum() < min_points:
            continue
        Q = np.column_stack([(P[sel] - p) @ u, (P[sel] - p) @ v])
        w = zone.circularity(Q, np.zeros(2))
        worst = w if worst is None else max(worst, w)
    return worst


def orientation(kind_tol: str, feature, P: NDArray, T: NDArray, datum_dir: NDArray, one_datum: bool) -> float:
    """Perpendicularity / parallelism / angularity zone of a plane (its points) or an axis."""
    Q = moved(P, T)
    a = datum_dir / np.linalg.norm(datum_dir)
    if feature.kind == "plane":
        n0 = np.asarray(feature.nominal["normal"], float)
        if not one_datum or abs(abs(n0 @ a) - 1) < 1e-9:
            return float(np.ptp(Q @ n0))
        from scipy.optimize import minimize_scalar

        def spread(phi):
            c, s = np.cos(phi), np.sin(phi)
            n = n0 * c + np.cross(a, n0) * s + a * (a @ n0) * (1 - c)  # Rodrigues about the datum normal
            return float(np.ptp(Q @ n))

        r = minimize_scalar(spread, bounds=(-0.1, 0.1), method="bounded", options={"xatol": 1e-10})
        return min(float(r.fun), spread(0.0))
    e1, e2, _ = axis_ends(feature.fit, P, T)
    d0 = np.asarray(feature.nominal["axis_dir"], float)
    if kind_tol == "parallelism" and abs(d0 @ a) < 1e-6:  # an axis parallel to a datum plane
        return float(abs((e2 - e1) @ a))
    return _perp_len(e2 - e1, d0)


def location(feature, P: NDArray, T: NDArray, surface) -> float:
    """Position zone value: twice the largest distance of the axis ends (cylinder), of the centre
    (sphere) or of the points (plane) from their true position."""
    nom = feature.nominal
    if feature.kind == "cylinder":
        e1, e2, _ = axis_ends(feature.fit, P, T)
        return 2.0 * float(fits.axis_distance(np.array([e1, e2]), nom["axis_point"], nom["axis_dir"]).max())
    if feature.kind == "sphere":
        c = T[:3, :3] @ feature.fit.params["center"] + T[:3, 3]
        return 2.0 * float(np.linalg.norm(c - nom["center"]))
    if feature.kind == "plane":
        return 2.0 * float(np.max(np.abs((moved(P, T) - nom["point"]) @ nom["normal"])))
    return 2.0 * float(np.max(np.abs(surface.signed_distance(moved(P, T), parity_check=False).signed)))


def opposed(fs) -> bool:
    """Two plane features facing away from each other: the sides of a slot or a tab (a width)."""
    return (
        len(fs) == 2
        and all(f.kind == "plane" and f.fit is not None for f in fs)
        and float(np.asarray(fs[0].nominal["normal"]) @ np.asarray(fs[1].nominal["normal"])) < -1 + 1e-6
    )


def width_location(fs, X: NDArray, T: NDArray) -> float:
    """Position of a width feature: twice the largest distance, over the feature's extent, of its
    derived centre plane (the mid-plane of the two fitted sides) from the nominal centre plane."""
    a, b = fs
    ma, mb = a.fit.params, b.fit.params
    n = ma["normal"] - mb["normal"]
    n = T[:3, :3] @ (n / np.linalg.norm(n))
    c = T[:3, :3] @ ((ma["point"] + mb["point"]) / 2) + T[:3, 3]
    n_nom = np.asarray(a.nominal["normal"], float)
    c_nom = (np.asarray(a.nominal["point"], float) + np.asarray(b.nominal["point"], float)) / 2
    Q = moved(X[np.concatenate([a.points, b.points])], T)
    on_mid = Q - np.outer((Q - c) @ n, n)  # the points' footprints on the measured centre plane
    return 2.0 * float(np.max(np.abs((on_mid - c_nom) @ n_nom)))


def runout(kind_tol: str, feature, P: NDArray, T: NDArray, axis_point: NDArray, axis_dir: NDArray) -> float:
    Q = moved(P, T)
    d = axis_dir / np.linalg.norm(axis_dir)
    t = (Q - axis_point) @ d
    value = t if feature.kind == "plane" else fits.axis_distance(Q, axis_point, d)
    if kind_tol == "total_runout" or feature.kind == "plane":
        return float(np.ptp(value))
    edges = np.linspace(t.min(), t.max() + 1e-12, 6)
    spans = [
        np.ptp(value[(t >= a) & (t < b)]) for a, b in zip(edges[:-1], edges[1:]) if ((t >= a) & (t < b)).sum() >= 10
    ]
    return float(max(spans)) if spans else float(np.ptp(value))


def bonus(tol, feature, dimensions, hole: bool) -> tuple[float, str]:
    """Bonus tolerance of a tolerance at MMC (M) or LMC (L) from the feature's measured size."""
    if not tol.material or feature.fit is None or "diameter" not in feature.fit.params:
        return 0.0, ""
    dim = next(
        (
            d
            for d in dimensions
            if d.kind == "diameter" and d.lower is not None and set(d.faces[0]) & set(feature.faces)
        ),
        None,
    )
    if dim is None:
        return 0.0, f"{tol.material} modifier: no size tolerance found on the feature, no bonus"
    lo, hi = dim.value - dim.lower, dim.value + dim.upper
    size = float(feature.fit.params["diameter"])
    if not lo <= size <= hi:
        return 0.0, f"{tol.material} modifier: size {size:.4f} outside its limits, no bonus"
    mmc = lo if hole else hi
    lmc = hi if hole else lo
    b = abs(size - (mmc if tol.material == "M" else lmc))
    return (
        b,
        f"bonus {b:.4f} from size {size:.4f} ({'MMC' if tol.material == 'M' else 'LMC'} "
        f"{mmc if tol.material == 'M' else lmc:.4f})",
    )
