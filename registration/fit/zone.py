"""Minimum-zone (Chebyshev) form values: flatness, cylindricity, sphericity, circularity.

The zone's width ``max(r) - min(r)`` over the points' residuals ``r(x)`` (distance along a plane's
normal, from a cylinder's axis, from a sphere's or circle's centre) is minimised over the
feature's orientation and location ``x`` by successive linear programming: each round linearises
``r`` about the current ``x`` and solves ``min hi - lo`` subject to ``lo <= r + J dx <= hi`` within a
trust region (HiGHS, through highspy). Only the points that can bound the zone take part (the most
extreme residuals, with every point checked after and violators added), so a face of 100,000
points costs a few small programmes. Starts from the least-squares fit, so the result is never
wider than the least-squares zone.
"""

from __future__ import annotations

import threading

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit.lsq import _basis


def _jacobian(residual, x: NDArray, r: NDArray, idx: NDArray) -> NDArray:
    J = np.empty((len(idx), len(x)))
    for k in range(len(x)):
        h = 1e-7 * max(1.0, abs(x[k]))
        xk = x.copy()
        xk[k] += h
        J[:, k] = (residual(xk, idx) - r[idx]) / h
    return J


_SOLVERS = threading.local()


def _highs():
    """One HiGHS instance per thread, reused: building one costs more than these small programmes."""
    h = getattr(_SOLVERS, "h", None)
    if h is None:
        try:  # the bare solver: highspy.Highs() adds Python callbacks and prints a banner on stdout
            from highspy._core import _Highs as Highs
        except ImportError:  # pragma: no cover - another highspy layout
            from highspy import Highs
        h = Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("presolve", "off")  # a few hundred rows, six columns: presolve is pure overhead
        _SOLVERS.h = h
    return h


OBJECTIVES = {"zone": (-1.0, 1.0), "inscribed": (-1.0, 0.0), "circumscribed": (0.0, 1.0)}  # costs of lo, hi


def _lp(r: NDArray, J: NDArray, radius: NDArray, objective: str = "zone"):
    """``min hi - lo`` (the zone; or ``-lo``: the largest inscribed; ``hi``: the smallest circumscribed) over
    ``dx`` (|dx| <= radius), ``lo <= r + J dx <= hi``: the step and the objective's value."""
    from highspy import HighsModelStatus
    from highspy import kHighsInf as inf

    n, p = J.shape
    h = _highs()
    h.clearModel()
    h.addVars(p + 2, np.r_[-radius, -inf, -inf], np.r_[radius, inf, inf])  # dx, lo, hi
    h.changeColsCost(p + 2, np.arange(p + 2, dtype=np.int32), np.r_[np.zeros(p), OBJECTIVES[objective]])
    # rows J dx - hi <= -r and -J dx + lo <= r, each with its p + 1 non-zeros
    vals = np.vstack([np.c_[J, -np.ones(n)], np.c_[-J, np.ones(n)]])
    cols = np.vstack([np.tile(np.r_[np.arange(p), p + 1], (n, 1)), np.tile(np.r_[np.arange(p), p], (n, 1))]).astype(
        np.int32
    )
    starts = np.arange(0, 2 * n * (p + 1), p + 1, dtype=np.int32)
    h.addRows(2 * n, np.full(2 * n, -inf), np.r_[-r, r], 2 * n * (p + 1), starts, cols.ravel(), vals.ravel())
    h.run()
    if h.getModelStatus() != HighsModelStatus.kOptimal:
        return None, None
    return np.array(h.getSolution().col_value[:p]), float(h.getInfo().objective_function_value)


def _measure(r: NDArray, objective: str) -> float:
    """What the objective minimises: the zone's width, minus the smallest residual, the largest."""
    return {"zone": lambda: r.max() - r.min(), "inscribed": lambda: -r.min(), "circumscribed": lambda: r.max()}[
        objective
    ]()


def minimum_zone(
    residual,
    x0: NDArray,
    scale: NDArray,
    n: int,
    *,
    rounds: int = 30,
    subset: int = 160,
    objective: str = "zone",
) -> tuple[float, NDArray]:
    """Width of the minimum zone of ``residual(x, idx)`` (residuals of the points ``idx``) and
    the ``x`` that attains it; ``scale`` : the trust region's half-width per parameter. With ``objective``
    "inscribed" the value is minus the largest smallest residual (the largest inscribed radius), with
    "circumscribed" the smallest largest one."""
    x = np.asarray(x0, dtype=np.float64).copy()
    all_idx = np.arange(n)
    r = residual(x, all_idx)
    best = float(_measure(r, objective))
    radius = np.asarray(scale, dtype=np.float64).copy()
    for _ in range(rounds):
        order = np.argsort(r)
        k = min(subset, n)
        idx = np.unique(np.r_[order[: k // 2], order[-(k - k // 2) :]])
        dx, predicted = _lp(r[idx], _jacobian(residual, x, r, idx), radius, objective)
        if dx is None or predicted >= best - 1e-9 * max(abs(best), 1e-300):  # nothing better within reach
            break
        x_new = x + dx
        r_new = residual(x_new, all_idx)
        width = float(_measure(r_new, objective))
        if width < best - 1e-15 * max(abs(best), 1.0):
            gain = best - width
            x, r, best = x_new, r_new, width
            exact = abs(width - predicted) <= 1e-9 * max(
                abs(width), 1e-300
            )  # no point outside the subset, no curvature
            if gain <= 1e-9 * max(abs(best), 1e-300) or (exact and np.all(np.abs(dx) < 0.5 * radius)):
                break  # (an interior step whose prediction held: the linearised optimum is the optimum)
        else:
            radius *= 0.25  # the linearisation overshot: shrink the trust region
            if np.all(radius < 1e-12 * np.maximum(np.abs(scale), 1e-300)):
                break
    return best, x


def _zone(res, n: int, ext: float, kinds: str) -> float:
    """The minimum zone of ``res`` from x = 0, the trust region sized from the starting zone: ten
    times its width for a translation ("t"), that over the points' extent for a rotation ("r")."""
    span = float(np.ptp(res(np.zeros(len(kinds)), np.arange(n)))) * 10 + 1e-12 * ext
    scale = np.array([min(0.05 * ext, span) if k == "t" else min(0.05, span / ext) for k in kinds])
    return minimum_zone(res, np.zeros(len(kinds)), scale, n)[0]


def _extent(Q: NDArray) -> float:
    return float(np.sqrt(np.mean(np.sum(Q**2, axis=1)))) or 1.0


def flatness(P: NDArray, normal: NDArray) -> float:
    P = np.asarray(P, float)
    Q = P - P.mean(0)
    n0 = np.asarray(normal, float) / np.linalg.norm(normal)
    u, v = _basis(n0)

    def res(x, idx):
        n = n0 + x[0] * u + x[1] * v
        return Q[idx] @ (n / np.linalg.norm(n))

    return _zone(res, len(P), _extent(Q), "rr")


def cylindricity(P: NDArray, axis_point: NDArray, axis_dir: NDArray) -> float:
    P = np.asarray(P, float)
    c = P.mean(0)
    d0 = np.asarray(axis_dir, float) / np.linalg.norm(axis_dir)
    u, v = _basis(d0)
    p0 = np.asarray(axis_point, float) - c
    p0 = p0 - (p0 @ d0) * d0
    Q = P - c

    def res(x, idx):
        d = d0 + x[2] * u + x[3] * v
        d = d / np.linalg.norm(d)
        w = Q[idx] - (p0 + x[0] * u + x[1] * v)
        return np.linalg.norm(w - np.outer(w @ d, d), axis=1)

    return _zone(res, len(P), _extent(Q), "ttrr")


def sphericity(P: NDArray, center: NDArray) -> float:
    Q = np.asarray(P, float) - np.asarray(center, float)
    return _zone(lambda x, idx: np.linalg.norm(Q[idx] - x, axis=1), len(Q), _extent(Q), "ttt")


def circularity(Q: NDArray, center: NDArray) -> float:
    """Minimum-zone roundness of 2-D points ``Q`` (one cross-section)."""
    W = np.asarray(Q, float) - np.asarray(center, float)
    return _zone(lambda x, idx: np.hypot(W[idx, 0] - x[0], W[idx, 1] - x[1]), len(W), _extent(W), "tt")
