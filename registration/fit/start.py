"""Least-squares fits from the points alone (no nominal to start from), as CMM software is tested on
NIST's reference data sets: closed forms for lines and planes, an algebraic start polished by
Gauss-Newton for circles and spheres, and for cylinders and cones a search over axis directions
(a Fibonacci sphere, each direction scored by a linear algebraic fit of the points projected along it)
whose best few are polished, the lowest sum of squares kept. Coordinates are centred on the
centroid and scaled by the points' RMS extent throughout, so the fits do not depend on the frame or
the unit."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit import lsq
from scanqc.registration.fit.lsq import _basis, gauss_newton


def spread(P: NDArray) -> NDArray:
    """Singular values of the centred points over sqrt(n): their RMS extent along three axes."""
    return np.linalg.svd(P - P.mean(0), compute_uv=False) / np.sqrt(len(P))


def line(P: NDArray) -> tuple[NDArray, NDArray]:
    """(the centroid, the unit direction of largest spread): the orthogonal least-squares line."""
    c = P.mean(0)
    return c, np.linalg.svd(P - c, full_matrices=False)[2][0]


def plane(P: NDArray) -> tuple[NDArray, NDArray]:
    """(the centroid, the unit normal): the orthogonal least-squares plane."""
    c = P.mean(0)
    return c, np.linalg.svd(P - c, full_matrices=False)[2][2]


def circle(P: NDArray) -> lsq.Fit:
    """NIST's plane-first circle: the least-squares plane, then the least-squares circle of the points
    projected into it (started from the algebraic circle)."""
    c, n = plane(P)
    u, v = _basis(n)
    Q = np.column_stack([(P - c) @ u, (P - c) @ v])
    a, b, r = _kasa(Q)
    return lsq.fit_circle(P, n, c + a * u + b * v, r)


def _kasa(Q: NDArray) -> tuple[float, float, float]:
    """The algebraic circle of 2-D points: x^2 + y^2 = 2 a x + 2 b y + k, linear in (a, b, k)."""
    A = np.column_stack([2 * Q, np.ones(len(Q))])
    (a, b, k), *_ = np.linalg.lstsq(A, np.sum(Q**2, axis=1), rcond=None)
    return float(a), float(b), float(np.sqrt(max(k + a * a + b * b, 1e-300)))


def sphere(P: NDArray) -> lsq.Fit:
    c = P.mean(0)
    Q = P - c
    A = np.column_stack([2 * Q, np.ones(len(Q))])
    x, *_ = np.linalg.lstsq(A, np.sum(Q**2, axis=1), rcond=None)
    return lsq.fit_sphere(P, c + x[:3], float(np.sqrt(max(x[3] + x[:3] @ x[:3], 1e-300))))


def directions(n: int = 600) -> NDArray:
    """``n`` unit vectors spread evenly over a hemisphere (z >= 0): the axis directions searched."""
    k = np.arange(n) + 0.5
    z = k / n
    phi = np.pi * (1 + np.sqrt(5.0)) * k
    s = np.sqrt(1 - z * z)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def _cylinder_score(Q: NDArray, d: NDArray) -> tuple[float, NDArray, float]:
    """(RMS of the algebraic circle's geometric residuals, axis point, radius) with the axis along ``d``."""
    u, v = _basis(d)
    W = np.column_stack([Q @ u, Q @ v])
    a, b, r = _kasa(W)
    res = np.hypot(W[:, 0] - a, W[:, 1] - b) - r
    return float(np.sqrt(np.mean(res**2))), a * u + b * v, r


SEARCH = 3000  # points the direction search scores on (a regular subset of larger sets); the polish uses all


def _subset(Q: NDArray) -> NDArray:
    return Q[:: max(1, len(Q) // SEARCH)]


def cylinder(P: NDArray, *, keep: int = 6) -> lsq.Fit:
    """The least-squares cylinder: every searched direction (and the points' three principal axes)
    scored, the best ``keep`` polished by Gauss-Newton, the lowest sum of squares kept; on a regular subset
    of a large set, the winner polished on every point."""
    c = P.mean(0)
    s = float(np.sqrt(np.mean(np.sum((P - c) ** 2, axis=1)))) or 1.0
    Q = _subset((P - c) / s)
    axes = np.linalg.svd(Q, full_matrices=False)[2]
    cands = np.vstack([axes, directions()])
    scored = sorted(((_cylinder_score(Q, d), d) for d in cands), key=lambda t: t[0][0])
    best = None
    for (_, q, r), d in scored[:keep]:
        f = lsq.fit_cylinder(Q, q, d, 2 * r)
        if best is None or f.residuals @ f.residuals < best.residuals @ best.residuals:
            best = f
    return _unscaled_cylinder(P, best, c, s)


def _unscaled_cylinder(P: NDArray, f: lsq.Fit, c: NDArray, s: float) -> lsq.Fit:
    """The scaled fit back in the points' frame, polished once more there."""
    return lsq.fit_cylinder(P, c + s * f.params["axis_point"], f.params["axis_dir"], s * f.params["diameter"])


def _cone_algebraic(Q: NDArray, d: NDArray):
    """(score, axis point level with the centroid, unit direction toward the larger radius, radius there,
    half angle) of the algebraic cone with its axis along ``d``: projected points on circles whose radius grows
    linearly with the height h, x^2 + y^2 = 2 a x + 2 b y + k + e h + f h^2, linear in (a, b, k, e, f)."""
    u, v = _basis(d)
    W = np.column_stack([Q @ u, Q @ v])
    h = Q @ d
    A = np.column_stack([2 * W, np.ones(len(Q)), h, h * h])
    (a, b, k, e, f), *_ = np.linalg.lstsq(A, np.sum(W**2, axis=1), rcond=None)
    r0 = float(np.sqrt(max(k + a * a + b * b, 1e-300)))
    slope = float(e / (2 * r0))  # d(radius)/dh at h = 0 (f ~ slope^2 for a true cone)
    direction = d if slope >= 0 else -d
    alpha = float(np.arctan(abs(slope)))
    rho = np.hypot(W[:, 0] - a, W[:, 1] - b)
    res = (rho - (r0 + slope * h)) * np.cos(alpha)
    return float(np.sqrt(np.mean(res**2))), a * u + b * v, direction, r0, alpha


def cone_residual(P: NDArray, p: NDArray, d: NDArray, s: float, alpha: float) -> NDArray:
    """NIST's signed orthogonal distance to the cone: rho cos(alpha) - h sin(alpha) - s, with h along the
    unit axis ``d`` from ``p`` (toward the larger radius), rho the distance from the axis, ``s`` the
    orthogonal distance from ``p`` to the surface (the radius at ``p`` is s / cos(alpha))."""
    w = P - p
    h = w @ d
    rho = np.linalg.norm(w - np.outer(h, d), axis=1)
    return rho * np.cos(alpha) - h * np.sin(alpha) - s


def _cone_polish(Q: NDArray, p0: NDArray, d0: NDArray, r0: float, alpha0: float):
    """Gauss-Newton on (axis point across the axis, axis tilt, s, alpha); returns (p, d, s, alpha, r, JtJ)."""
    u, v = _basis(d0)

    def unpack(x):
        d = d0 + x[2] * u + x[3] * v
        return p0 + x[0] * u + x[1] * v, d / np.linalg.norm(d), x[4], x[5]

    x, r, JtJ = gauss_newton(lambda x: cone_residual(Q, *unpack(x)), np.r_[0, 0, 0, 0, r0 * np.cos(alpha0), alpha0])
    p, d, s, alpha = unpack(x)
    return p, d, float(s), float(alpha), r, JtJ


def cone(P: NDArray, *, keep: int = 6):
    """The least-squares cone (NIST's parameters): (point on the axis nearest the centroid, unit direction
    toward the larger radius, s, half angle in rad, residuals, J^T J); searched on a regular subset of a large
    set, polished on every point."""
    c = P.mean(0)
    sc = float(np.sqrt(np.mean(np.sum((P - c) ** 2, axis=1)))) or 1.0
    Q = _subset((P - c) / sc)
    axes = np.linalg.svd(Q, full_matrices=False)[2]
    scored = sorted((_cone_algebraic(Q, d) for d in np.vstack([axes, directions()])), key=lambda t: t[0])
    best = None
    for _, q, d, r0, alpha in scored[:keep]:
        out = _cone_polish(Q, q, d, r0, alpha)
        if best is None or out[4] @ out[4] < best[4] @ best[4]:
            best = out
    p, d, s, alpha, _, JtJ = best
    if alpha < 0:  # the same surface with the axis the other way
        d, alpha = -d, -alpha
    p = p - (p @ d) * d  # the axis point level with the centroid (h = 0 there: s unchanged)
    pp, dd, ss, aa, r, JtJ2 = _cone_polish((P - c), p * sc, d, s * sc / np.cos(alpha), alpha)  # polished in units
    pp = pp - (pp @ dd) * dd
    return c + pp, dd, ss, aa, r, JtJ2
