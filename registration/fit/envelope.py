"""Chebyshev fits of an element, started from its least-squares fit: the minimum zone (the narrowest pair
of parallel lines or planes, concentric circles, spheres or coaxial cylinders, or cones, that holds the
points: ASME Y14.5 / ISO 1101 form) and the mating envelopes of holes and shafts (the largest inscribed and
the smallest circumscribed circle, sphere or cylinder: ASME Y14.5's actual mating envelope). Solved by
successive linear programming (:func:`.zone.minimum_zone`); an envelope the points do not bound (the
inscribed circle of an arc, which grows without end) is refused with the reason."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit.lsq import _basis
from scanqc.registration.fit.start import cone_residual, directions
from scanqc.registration.fit.zone import minimum_zone

ENVELOPES = ("circle", "sphere", "cylinder")  # the shapes that have inscribed and circumscribed envelopes
OBJECTIVE = {"minimum-zone": "zone", "max-inscribed": "inscribed", "min-circumscribed": "circumscribed"}


def _open_side(W: NDArray) -> bool:
    """Whether every direction ``W`` (from a centre or an axis) lies in one half-space: then nothing holds an
    inscribed element in, and it grows without end."""
    if W.shape[1] == 2:
        a = np.sort(np.arctan2(W[:, 1], W[:, 0]))
        gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
        return bool(gaps.max() >= np.pi - 1e-9)
    dirs = np.vstack([directions(2000), -directions(2000)])
    return bool(np.any(np.all(W @ dirs.T >= -1e-12, axis=0)))


def chebyshev(P: NDArray, shape: str, method: str, lsq: dict):
    """(parameters, residuals about them, form) of the Chebyshev fit, or why it cannot be had."""
    objective = OBJECTIVE[method]
    if objective != "zone" and shape not in ENVELOPES:
        from scanqc.registration.errors import ParameterError

        raise ParameterError(f"{method} applies to a circle, sphere or cylinder, not a {shape}")
    return {
        "line": _line,
        "plane": _plane,
        "circle": _circle,
        "sphere": _sphere,
        "cylinder": _cylinder,
        "cone": _cone,
    }[shape](P, lsq, objective)


def _ext(Q: NDArray) -> float:
    return float(np.sqrt(np.mean(np.sum(Q**2, axis=1)))) or 1.0


def _solve(res, n: int, ext: float, kinds: str, objective: str):
    """The optimum of ``res`` from x = 0 (trust region: ten times the start's spread for a translation, that over
    the extent for a rotation); returns (value, x)."""
    r0 = res(np.zeros(len(kinds)), np.arange(n))
    span = float(np.ptp(r0)) * 10 + 1e-9 * ext
    scale = np.array([min(0.2 * ext, span) if k == "t" else min(0.2, span / ext) for k in kinds])
    return minimum_zone(res, np.zeros(len(kinds)), scale, n, objective=objective, rounds=200)


def _line(P, lsq, objective):
    c, d0 = lsq["point"], lsq["direction"]
    u, v = _basis(d0)
    Q = P - c
    planar = np.linalg.svd(Q, compute_uv=False)[2] <= 1e-9 * np.linalg.svd(Q, compute_uv=False)[0]
    if planar:  # a 2-D line: two parallel lines in the data's plane
        n = np.cross(d0, np.cross(Q[np.argmax(np.abs(Q @ u) + np.abs(Q @ v))], d0))
        n /= np.linalg.norm(n)

        def res(x, idx):
            m = n + x[1] * d0
            return Q[idx] @ (m / np.linalg.norm(m)) - x[0]

        width, x = _solve(res, len(P), _ext(Q), "tr", "zone")
        r = res(x, np.arange(len(P)))
        mid = 0.5 * (r.max() + r.min())
        m = (n + x[1] * d0) / np.linalg.norm(n + x[1] * d0)
        return {"point": c + (x[0] + mid) * m, "direction": np.cross(m, np.cross(d0, m))}, r - mid, float(width)

    def dist(x, idx):  # 3-D straightness: the thinnest cylinder about a line
        d = d0 + x[2] * u + x[3] * v
        d = d / np.linalg.norm(d)
        w = Q[idx] - (x[0] * u + x[1] * v)
        return np.linalg.norm(w - np.outer(w @ d, d), axis=1)

    top, x = _solve(dist, len(P), _ext(Q), "ttrr", "circumscribed")
    d = d0 + x[2] * u + x[3] * v
    return {"point": c + x[0] * u + x[1] * v, "direction": d / np.linalg.norm(d)}, dist(x, np.arange(len(P))), 2 * top


def _plane(P, lsq, objective):
    c, n0 = lsq["point"], lsq["normal"]
    u, v = _basis(n0)
    Q = P - c

    def res(x, idx):
        n = n0 + x[0] * u + x[1] * v
        return Q[idx] @ (n / np.linalg.norm(n))

    width, x = _solve(res, len(P), _ext(Q), "rr", "zone")
    n = (n0 + x[0] * u + x[1] * v) / np.linalg.norm(n0 + x[0] * u + x[1] * v)
    r = Q @ n
    mid = 0.5 * (r.max() + r.min())
    return {"point": c + mid * n, "normal": n}, r - mid, float(width)


def _radial(values: NDArray, objective: str) -> float:
    """The element's radius: the zone's mid radius, the inscribed (smallest) or the circumscribed (largest)."""
    return {"zone": 0.5 * (values.max() + values.min()), "inscribed": values.min(), "circumscribed": values.max()}[
        objective
    ]


def _circle(P, lsq, objective):
    n = lsq["normal"]
    c0 = lsq["center"]
    u, v = _basis(n)
    W = np.column_stack([(P - c0) @ u, (P - c0) @ v])  # in the least-squares plane (NIST's plane-first circle)
    if objective == "inscribed" and _open_side(W):
        return "the points span no more than half a circle: no inscribed circle is held by them"

    def res(x, idx):
        return np.hypot(W[idx, 0] - x[0], W[idx, 1] - x[1])

    _, x = _solve(res, len(P), _ext(W), "tt", objective)
    rho = res(x, np.arange(len(P)))
    r = _radial(rho, objective)
    params = {"center": c0 + x[0] * u + x[1] * v, "normal": n, "diameter": 2 * r, "radius": r}
    return params, rho - r, float(rho.max() - rho.min())


def _sphere(P, lsq, objective):
    Q = P - lsq["center"]
    if objective == "inscribed" and _open_side(Q):
        return "the points lie on one side of the sphere: no inscribed sphere is held by them"

    def res(x, idx):
        return np.linalg.norm(Q[idx] - x, axis=1)

    _, x = _solve(res, len(P), _ext(Q), "ttt", objective)
    rho = res(x, np.arange(len(P)))
    r = _radial(rho, objective)
    return {"center": lsq["center"] + x, "diameter": 2 * r, "radius": r}, rho - r, float(rho.max() - rho.min())


def _cylinder(P, lsq, objective):
    p0, d0 = lsq["point"], lsq["direction"]
    u, v = _basis(d0)
    Q = P - p0
    if objective == "inscribed" and _open_side(np.column_stack([Q @ u, Q @ v])):
        return "the points span no more than half the cylinder's round: no inscribed cylinder is held by them"

    def res(x, idx):
        d = d0 + x[2] * u + x[3] * v
        d = d / np.linalg.norm(d)
        w = Q[idx] - (x[0] * u + x[1] * v)
        return np.linalg.norm(w - np.outer(w @ d, d), axis=1)

    _, x = _solve(res, len(P), _ext(Q), "ttrr", objective)
    rho = res(x, np.arange(len(P)))
    r = _radial(rho, objective)
    d = (d0 + x[2] * u + x[3] * v) / np.linalg.norm(d0 + x[2] * u + x[3] * v)
    q = p0 + x[0] * u + x[1] * v
    q = q + ((P.mean(0) - q) @ d) * d
    return {"point": q, "direction": d, "diameter": 2 * r, "radius": r}, rho - r, float(rho.max() - rho.min())


def _cone(P, lsq, objective):
    p0, d0 = lsq["point"], lsq["direction"]
    alpha0 = np.radians(lsq["apex_angle_deg"] / 2)
    u, v = _basis(d0)
    Q = P - p0

    def res(x, idx):  # the zone about a cone of free axis and angle (its offset s does not change a width)
        d = d0 + x[2] * u + x[3] * v
        d = d / np.linalg.norm(d)
        return cone_residual(Q[idx], x[0] * u + x[1] * v, d, 0.0, alpha0 + x[4])

    width, x = _solve(res, len(P), _ext(Q), "ttrrr", "zone")
    r = res(x, np.arange(len(P)))
    mid = 0.5 * (r.max() + r.min())
    d = (d0 + x[2] * u + x[3] * v) / np.linalg.norm(d0 + x[2] * u + x[3] * v)
    alpha = alpha0 + x[4]
    q = p0 + x[0] * u + x[1] * v
    h = (P.mean(0) - q) @ d
    q = q + h * d  # level with the centroid: the orthogonal offset there is mid + h sin(alpha)
    s = mid + h * np.sin(alpha)
    params = {"point": q, "direction": d, "radius": s / np.cos(alpha), "apex_angle_deg": float(np.degrees(2 * alpha))}
    return params, r - mid, float(width)
