"""Tolerances placed on supplemental curves (:mod:`scanqc.registration.cad.supplemental`), judged on the scan.

A curve of supplemental geometry (a line element of a face, a section line) is no face, so no feature owns its
points. Its points are those of the scan in a strip along it on the surface it lies on: within ``STRIP`` scan
spacings across it, near the surface, where the part's surface faces as it does under the curve (so the
neighbouring face at an edge is not taken). Straightness of a line element is then the minimum zone of the
points' deviations from the surface against their place along it (the element's plane holds its direction and
the surface normal); a profile of a line is twice the largest deviation, on the datums when it names any.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.gdt import evaluate as ev
from scanqc.registration.gdt.lines import MIN_ELEMENT, line_zone

STRIP = 1.5  # the strip's half-width across the curve, in scan spacings
MIN_COVER = 0.5  # share of the curve's length its points must span
FACING = np.cos(np.radians(30.0))  # the surface under a point faces within this of the surface under the curve
ON_SURFACE = 0.9  # share of a bounded curve's length that must lie on the part's surface
KINDS = ("straightness", "profile_of_line")


def _dense(Q: NDArray, step: float) -> tuple[NDArray, NDArray, NDArray]:
    """The polyline resampled every ``step`` or closer: points, unit tangents, length along it."""
    pts, tans = [], []
    for a, b in zip(Q[:-1], Q[1:]):
        L = float(np.linalg.norm(b - a))
        if L == 0:
            continue
        n = max(int(np.ceil(L / step)), 1)
        pts.append(a + np.outer(np.arange(n) / n, b - a))
        tans.append(np.broadcast_to((b - a) / L, (n, 3)))
    if not pts:
        raise ValueError("the curve has no length")
    P = np.concatenate(pts + [Q[-1:]])
    T = np.concatenate(tans + [tans[-1][-1:]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    return P, T, s


def _on_surface(ctx, el, step: float) -> tuple[NDArray, NDArray, NDArray] | str:
    """The curve's samples that lie on the part (a bare line: its longest run on the part), or why not."""
    Q0 = np.asarray(el.points, float)
    if not el.bounded:
        d = (Q0[1] - Q0[0]) / np.linalg.norm(Q0[1] - Q0[0])
        reach = float(np.linalg.norm(np.ptp(ctx.mesh.vertices, axis=0)))
        Q0 = np.array([Q0[0] - reach * d, Q0[0] + reach * d])
    Q, T, s = _dense(Q0, step)
    off = np.abs(ctx.surface.signed_distance(Q, parity_check=False).signed)
    on = off <= max(2.0 * ctx.spacing, 20.0 * (ctx.mesh.brep.deflection or 0.0))
    if el.bounded and on.mean() < ON_SURFACE:
        return f"the curve does not lie on the part's surface ({1 - on.mean():.0%} of its length is off it)"
    if not el.bounded:
        runs = np.split(np.arange(len(on)), np.flatnonzero(np.diff(on.astype(int))) + 1)
        best = max((r for r in runs if on[r[0]]), key=len, default=None)
        if best is None or len(best) < 2:
            return "the line does not meet the part's surface"
        Q, T, s = Q[best], T[best], s[best] - s[best[0]]
    return Q, T, s


def strip(ctx, el) -> tuple[NDArray, NDArray, str]:
    """(scan point indices, their place along the curve, why not) of the strip along one curve."""
    from scipy.spatial import cKDTree

    half = STRIP * ctx.spacing
    got = _on_surface(ctx, el, 0.5 * ctx.spacing)
    if isinstance(got, str):
        return np.zeros(0, np.int64), np.zeros(0), got
    Q, T, s = got
    N = ctx.surface.outward_normals(Q)
    height = max(20.0 * ctx.spacing, 1e-3 * float(s[-1]))
    dist, j = cKDTree(Q).query(ctx.X, distance_upper_bound=float(np.hypot(half, height)) + ctx.spacing)
    cand = np.flatnonzero(np.isfinite(dist))
    j = j[cand]
    w = ctx.X[cand] - Q[j]
    across = np.einsum("ij,ij->i", w, np.cross(N[j], T[j]))
    along = s[j] + np.einsum("ij,ij->i", w, T[j])
    keep = (np.abs(across) <= half) & (np.abs(np.einsum("ij,ij->i", w, N[j])) <= height)
    keep &= (along >= 0) & (along <= s[-1]) & np.isfinite(ctx.dev[cand])
    cand, along, j = cand[keep], along[keep], j[keep]
    if len(cand):
        facing = np.einsum("ij,ij->i", ctx.surface.outward_normals(ctx.X[cand]), N[j]) >= FACING
        cand, along = cand[facing], along[facing]
    if len(cand) < MIN_ELEMENT:
        return cand, along, f"too few scan points along the curve ({len(cand)} within {half:.3g} of it)"
    cover = float(np.ptp(along)) / float(s[-1])
    if cover < MIN_COVER:
        return cand, along, f"the scan covers {cover:.0%} of the curve's length (at least {MIN_COVER:.0%} is needed)"
    return cand, along, ""


def _straight(el) -> bool:
    Q = np.asarray(el.points, float)
    if not el.bounded or len(Q) == 2:
        return True
    d = Q[-1] - Q[0]
    L = float(np.linalg.norm(d))
    if L == 0:
        return False
    w = Q - Q[0]
    off = np.linalg.norm(w - np.outer(w @ d / L, d / L), axis=1)
    return float(off.max()) <= 1e-6 * L


def _smoothed(along: NDArray, h: NDArray, k: int) -> NDArray:
    """``h`` through a local line over each point's ``k`` nearest along the curve: a low-pass that keeps the
    element's slope and its ends (a plain mean of neighbours would lift a bowed element's ends toward its middle)."""
    from scipy.spatial import cKDTree

    _, nn = cKDTree(along[:, None]).query(along[:, None], k=min(k, len(along)))
    A, H = along[nn], h[nn]
    da, dh = A - A.mean(axis=1, keepdims=True), H - H.mean(axis=1, keepdims=True)
    ss = np.einsum("ij,ij->i", da, da)
    slope = np.where(ss > 0, np.einsum("ij,ij->i", da, dh) / np.where(ss > 0, ss, 1.0), 0.0)
    return H.mean(axis=1) + slope * (along - A.mean(axis=1))


def _noise(along: NDArray, h: NDArray) -> float:
    """The scan's noise along the element, from successive points' differences (robust; the form is no part of it)."""
    d = np.diff(h[np.argsort(along)])
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0)) if len(d) > 2 else 0.0


def _one(tol, el, ctx) -> tuple[float, float, str] | str:
    idx, along, why = strip(ctx, el)
    if why:
        return why
    h = np.asarray(ctx.dev[idx], float)
    label = f"'{el.name}'" if el.name else "a curve"
    what = (
        f"{label} of supplemental geometry ({el.kind}): {len(idx)} scan points within {STRIP * ctx.spacing:.3g} of it"
    )
    if tol.kind == "straightness":
        if tol.diameter_zone or not _straight(el):
            return "straightness is judged on a straight line element; this supplemental curve is not one"
        u, k = _noise(along, h), int(ctx.form_filter)
        if k > 1:
            h = _smoothed(along, h, k)
        return line_zone(along, h), u, "line element " + what
    if not tol.datums:
        return 2.0 * float(np.max(np.abs(h))), ctx.fit_u, "best fit (no datums); " + what
    fr = ctx.frame(tuple(tol.datums))
    if not fr.ok:
        return fr.why
    T, u_datum, free, _ = fr.value
    d = ctx.surface.signed_distance(ev.moved(ctx.X[idx], T), parity_check=False).signed
    note = "; ".join(x for x in (("free: " + ", ".join(free)) if free else "", what) if x)
    return 2.0 * float(np.max(np.abs(d))), 2.0 * float(np.hypot(ctx.fit_u, u_datum)), note


def judge_on_elements(tol, ctx) -> tuple[float | None, float | None, str]:
    """(value, standard uncertainty, note) of a tolerance placed on supplemental curves (the worst curve)."""
    if tol.unread and not tol.elements:
        return None, None, f"its supplemental geometry ({', '.join(sorted(set(tol.unread)))}) is not read"
    if tol.kind not in KINDS:
        return (
            None,
            None,
            f"a {tol.kind.replace('_', ' ')} on a supplemental curve is not evaluated"
            " (straightness and profile of a line are)",
        )
    got = [_one(tol, el, ctx) for el in tol.elements]
    bad = next((g for g in got if isinstance(g, str)), None)
    if bad is not None:
        return None, None, bad
    v, u, note = max(got, key=lambda g: g[0])
    if tol.unread:
        note += f"; not read: {', '.join(sorted(set(tol.unread)))}"
    return v, u, note
