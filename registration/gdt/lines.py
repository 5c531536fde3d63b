"""Straightness and symmetry: the tolerances judged on derived elements of a feature (its line
elements, its derived median line, its median points) rather than on its fitted parameters.

- **Straightness of line elements** (ASME Y14.5 5.4.1, no diameter symbol): every line element
  must lie between two parallel lines ``t`` apart. On a cylinder the elements are its generatrices
  (``ELEMENTS`` of them around the axis, each the points in a narrow angular band, as distance from
  the fitted axis against height); on a plane they are strips along both in-plane principal
  directions (the drawing's view, which says which direction is meant, is not in the file, so the
  worse direction is reported, and that is said). Each element's zone is its exact minimum zone: the
  narrowest pair of parallel lines holding its points (the minimum width of their convex hull).
- **Straightness of the derived median line** (a diameter symbol on a cylinder's tolerance): the
  centres of ``SECTIONS`` thin cross-sections from end to end (circles of the fitted radius, fitted to each section's
  points) must lie in a cylinder of diameter ``t``; the smallest such cylinder is searched from the
  least-squares line through them.
- **Symmetry** (ASME Y14.5-2009 7.7.2) of a width feature (two opposed planes): the median points of
  opposed elements, the mid-points of the two sides' mean heights over a grid of cells in the centre
  plane, must lie between two planes ``t`` apart centred on the datum centre plane (the nominal centre
  plane once the scan is on its datums).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit.lsq import _basis

ELEMENTS = 8  # line elements: generatrices of a cylinder, strips of a plane per direction
SECTIONS = 21  # cross-sections of a cylinder for its derived median line (thin slices, the first and last at its ends)
MIN_ELEMENT = 10  # points a line element or a cross-section needs
MAX_TILT = np.radians(30.0)  # a line element's zone is measured within this of its own direction


def line_zone(t: NDArray, h: NDArray) -> float:
    """Minimum-zone straightness of a 2-D profile (``t`` along the element, ``h`` across): the
    narrowest pair of parallel lines holding every point, lines within ``MAX_TILT`` of the t axis
    (the minimum width of a convex polygon is attained with one of its edges on a line)."""
    Q = np.column_stack([t - np.mean(t), h - np.mean(h)])
    if len(Q) < 3 or np.ptp(Q[:, 0]) == 0:
        return float(np.ptp(Q[:, 1]))
    hull = _hull(Q)
    best = float(np.ptp(Q[:, 1]))  # the t axis itself (a level line)
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        e = b - a
        L = float(np.hypot(*e))
        if L == 0 or abs((np.arctan2(e[1], e[0]) + np.pi / 2) % np.pi - np.pi / 2) > MAX_TILT:
            continue
        nrm = np.array([-e[1], e[0]]) / L
        best = min(best, float(np.ptp(hull @ nrm)))
    return best


def _hull(Q: NDArray) -> NDArray:
    """Vertices of the 2-D convex hull (Andrew's monotone chain), counter-clockwise."""
    P = Q[np.lexsort((Q[:, 1], Q[:, 0]))]

    def half(points):
        out: list = []
        for p in points:
            while (
                len(out) >= 2
                and (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                <= 0
            ):
                out.pop()
            out.append(p)
        return out

    lower, upper = half(P), half(P[::-1])
    return np.array(lower[:-1] + upper[:-1])


def cylinder_elements(P: NDArray, point: NDArray, direction: NDArray) -> tuple[float | None, int, int]:
    """Worst line-element straightness of a cylinder's generatrices (see :func:`_worst`)."""
    d = direction / np.linalg.norm(direction)
    u, v = _basis(d)
    W = P - point
    t = W @ d
    R = W - np.outer(t, d)
    r = np.linalg.norm(R, axis=1)
    ang = np.arctan2(R @ v, R @ u)
    half = np.pi / ELEMENTS / 2
    zones = []
    for k in range(ELEMENTS):
        off = np.angle(np.exp(1j * (ang - 2 * np.pi * k / ELEMENTS)))
        sel = np.abs(off) < half
        if sel.sum() >= MIN_ELEMENT and np.ptp(t[sel]) >= 0.5 * np.ptp(t):
            zones.append((line_zone(t[sel], r[sel]), int(sel.sum())))
    return _worst(zones)


def _worst(zones: list) -> tuple[float | None, int, int]:
    """(largest zone or None, how many elements, the fewest points an element had)."""
    if not zones:
        return None, 0, 0
    return max(z for z, _ in zones), len(zones), min(n for _, n in zones)


def plane_elements(P: NDArray, normal: NDArray) -> tuple[float | None, int, int]:
    """Worst line-element straightness over strips along both in-plane principal directions (see :func:`_worst`)."""
    n0 = normal / np.linalg.norm(normal)
    Q = P - P.mean(0)
    h = Q @ n0
    F = Q - np.outer(h, n0)
    _, _, Vt = np.linalg.svd(F, full_matrices=False)
    zones = []
    for along, across in ((Vt[0], Vt[1]), (Vt[1], Vt[0])):
        t, s = F @ along, F @ across
        width = np.ptp(s) / (3 * ELEMENTS)
        for c in np.linspace(s.min(), s.max(), ELEMENTS + 2)[1:-1]:
            sel = np.abs(s - c) < width / 2
            if sel.sum() >= MIN_ELEMENT and np.ptp(t[sel]) >= 0.5 * np.ptp(t):
                zones.append((line_zone(t[sel], h[sel]), int(sel.sum())))
    return _worst(zones)


def _section_centre(Q2: NDArray, radius: float) -> NDArray:
    """Centre of a circle of known ``radius`` through 2-D points (Gauss-Newton from their centroid
    pushed back by the radius: a section seen from one side is an arc)."""
    m = Q2.mean(0)
    c = m.copy()
    for _ in range(30):
        w = Q2 - c
        rho = np.maximum(np.hypot(w[:, 0], w[:, 1]), 1e-300)
        J = -w / rho[:, None]
        step, *_ = np.linalg.lstsq(J, -(rho - radius), rcond=None)
        c = c + step
        if np.hypot(*step) < 1e-12 * max(radius, 1.0):
            break
    return c


def median_line(P: NDArray, point: NDArray, direction: NDArray, radius: float) -> tuple[float | None, int, int]:
    """Diameter of the smallest cylinder holding the cross-sections' centres (derived median line), how
    many sections, the fewest points a section had."""
    d = direction / np.linalg.norm(direction)
    u, v = _basis(d)
    W = P - point
    t = W @ d
    w = np.ptp(t) / (2 * SECTIONS)
    C, counts = [], []
    for m in np.linspace(t.min() + w / 2, t.max() - w / 2, SECTIONS):
        sel = np.abs(t - m) <= w / 2
        if sel.sum() < MIN_ELEMENT:
            continue
        c2 = _section_centre(np.column_stack([W[sel] @ u, W[sel] @ v]), radius)
        C.append(point + d * m + c2[0] * u + c2[1] * v)
        counts.append(int(sel.sum()))
    if len(C) < 3:
        return None, len(C), min(counts, default=0)
    return 2.0 * _enclosing_line(np.array(C)), len(C), min(counts)


def _enclosing_line(C: NDArray) -> float:
    """Smallest largest distance of points ``C`` from a line (from their least-squares line)."""
    from scipy.optimize import minimize

    c0 = C.mean(0)
    _, _, Vt = np.linalg.svd(C - c0, full_matrices=False)
    d0 = Vt[0]
    u, v = _basis(d0)

    def worst(x):
        d = d0 + x[2] * u + x[3] * v
        d = d / np.linalg.norm(d)
        w = C - (c0 + x[0] * u + x[1] * v)
        return float(np.max(np.linalg.norm(w - np.outer(w @ d, d), axis=1)))

    start = worst(np.zeros(4))
    ext = float(np.ptp(C @ d0)) or 1.0
    r = minimize(
        worst,
        np.zeros(4),
        method="Nelder-Mead",
        options={
            "xatol": 1e-9 * ext,
            "fatol": 1e-12 * max(start, 1e-300),
            "maxiter": 4000,
            "initial_simplex": np.vstack([np.zeros(4), np.diag([start, start, start / ext, start / ext])]),
        },
    )
    return min(float(r.fun), start)


def symmetry(Qa: NDArray, Qb: NDArray, centre: NDArray, normal: NDArray, cell: float) -> tuple[float | None, int]:
    """Twice the largest distance of the median points (mid-points of the two sides' mean heights in
    each cell of the centre plane both sides reach) from the centre plane, and how many cells."""
    n = normal / np.linalg.norm(normal)
    u, v = _basis(n)
    cells = {}
    for side, Q in enumerate((Qa, Qb)):
        W = Q - centre
        key = np.floor(np.column_stack([W @ u, W @ v]) / cell).astype(np.int64)
        h = W @ n
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        mean = np.bincount(inv, h, len(uniq)) / np.bincount(inv, None, len(uniq))
        for k, m in zip(map(tuple, uniq), mean):
            cells.setdefault(k, [None, None])[side] = m
    mids = [(a + b) / 2 for a, b in cells.values() if a is not None and b is not None]
    if len(mids) < 3:
        return None, len(mids)
    return 2.0 * float(np.max(np.abs(mids))), len(mids)


def judge_straightness(tol, fs, X: NDArray, form_filter: int) -> tuple[float | None, float | None, str]:
    """(value, standard uncertainty, note) of a straightness tolerance over its features (the worst)."""
    from scanqc.registration.gdt.features import _radial, low_pass

    got = []
    for f in fs:
        P, k = X[f.points], int(form_filter)
        if f.kind == "cylinder" and tol.diameter_zone:
            p, d = f.fit.params["axis_point"], f.fit.params["axis_dir"]
            v, n, m = median_line(P, p, d, f.fit.params["diameter"] / 2)
            what = f"derived median line ({n} cross-sections, {m} or more points each)"
        elif f.kind == "cylinder":
            p, d = f.fit.params["axis_point"], f.fit.params["axis_dir"]
            v, n, m = cylinder_elements(low_pass(P, f.fit.residuals, _radial(P, p, d), k) if k > 1 else P, p, d)
            what = f"line elements ({n} generatrices, {m} or more points each)"
        elif f.kind == "plane" and not tol.diameter_zone:
            nrm = f.fit.params["normal"]
            v, n, m = plane_elements(
                low_pass(P, f.fit.residuals, np.broadcast_to(nrm, P.shape), k) if k > 1 else P, nrm
            )
            what = (
                f"line elements ({n} strips along both in-plane principal directions, {m} or more points each; the "
                "drawing's view, which says which direction is meant, is not in the file: the worse is reported)"
            )
        else:
            zone_of = "a derived median line (a diameter zone)" if tol.diameter_zone else "line elements"
            return None, None, f"straightness of {zone_of} of a {f.kind} is not measured (a cylinder's or a plane's is)"
        if v is None:
            return None, None, f"{f.id}: too few scan points for its {what.split(' (')[0]}"
        got.append((v, f.form_u or f.fit.sigma, what))
    v, u, what = max(got, key=lambda g: g[0])
    return v, u, what


def judge_symmetry(
    fs, X: NDArray, T: NDArray, u_datum: float, spacing: float
) -> tuple[float | None, float | None, str]:
    """(value, standard uncertainty, note) of a symmetry tolerance on a width feature, the scan on its datums."""
    from scanqc.registration.gdt.evaluate import moved, opposed

    if not opposed(fs):
        kinds = " and ".join(f.kind for f in fs) or "nothing"
        return (
            None,
            None,
            f"symmetry is measured on a width feature (two opposed planes: a slot or a tab); its feature is {kinds}",
        )
    a, b = fs
    n = np.asarray(a.nominal["normal"], float)
    centre = (np.asarray(a.nominal["point"], float) + np.asarray(b.nominal["point"], float)) / 2
    Qa, Qb = moved(X[a.points], T), moved(X[b.points], T)
    u, v = _basis(n)
    F = np.vstack([Qa, Qb]) - centre
    ext = float(max(np.ptp(F @ u), np.ptp(F @ v)))
    cell = max(ext / 20, 3 * spacing)
    value, cells = symmetry(Qa, Qb, centre, n, cell)
    if value is None:
        return None, None, f"its two sides face each other over only {cells} cells of {cell:.3g}: too few median points"
    u_f = float(np.hypot(a.fit.u["location"], b.fit.u["location"])) / 2
    return value, 2.0 * float(np.hypot(u_f, u_datum)), f"median points of {cells} cells of {cell:.3g} across the width"
