"""Fit one geometric element to points, as a CMM's software does: line, plane, circle, sphere, cylinder or
cone, by least squares (ASME B89.4.10, NIST's reference fits) or by a Chebyshev criterion (minimum zone,
maximum inscribed, minimum circumscribed: :mod:`.envelope`). The result is frozen data with the shape's
parameters in NIST's conventions (a point: the centroid, or the axis point nearest it; a unit direction,
a cone's toward its larger radius), the residuals, the form, and ``failed`` with a reason when the points do
not determine the shape (too few, collinear for a plane, on a plane for a sphere or cylinder, ...)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scanqc.registration.errors import InputError, ParameterError, Problem
from scanqc.registration.fit import start

SHAPES = ("line", "plane", "circle", "sphere", "cylinder", "cone")
METHODS = ("least-squares", "minimum-zone", "max-inscribed", "min-circumscribed")
NEED = {"line": 2, "plane": 3, "circle": 3, "sphere": 4, "cylinder": 5, "cone": 6}
FLAT = 1e-9  # a spread this small against the largest is none: the points lie in fewer dimensions


@dataclass(frozen=True, eq=False)
class ShapeFit:
    """``parameters`` by shape: line point, direction; plane point, normal; circle center, normal, diameter,
    radius; sphere center, diameter, radius; cylinder point (on the axis), direction, diameter, radius; cone
    point (on the axis), direction (toward the larger radius), radius (at point), apex_angle_deg. ``residuals``:
    signed distances to the element (outward positive; a 3-D line's are distances from it). ``form``: their
    peak to valley (a 3-D line: the diameter of the cylinder about it that holds them)."""

    status: Literal["ok", "failed"]
    shape: str
    method: str
    n: int
    reason: str = ""
    parameters: dict = field(default_factory=dict)
    residuals: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    form: float | None = None
    problems: tuple[Problem, ...] = ()
    support: tuple[int, ...] = ()  # a Chebyshev fit's support: the points on its zone's or envelope's bounds
    certified: bool | None = None  # the same fit over the support alone gives the same value (None: least squares)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        r = self.residuals
        stats = {"rms": float(np.sqrt(np.mean(r**2))), "min": float(r.min()), "max": float(r.max())} if len(r) else None
        return {
            "status": self.status,
            "reason": self.reason,
            "shape": self.shape,
            "method": self.method,
            "n": self.n,
            "parameters": {k: (np.asarray(v).tolist() if np.ndim(v) else float(v)) for k, v in self.parameters.items()},
            "residuals": stats,
            "form": self.form,
            "support": list(self.support),
            "certified": self.certified,
            "problems": [p.to_dict() for p in self.problems],
        }


def _failed(shape: str, method: str, n: int, code: str, why: str) -> ShapeFit:
    return ShapeFit("failed", shape, method, n, why, problems=(Problem(code, why),))


def _points(points: ArrayLike) -> NDArray:
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"points must be an (N, 3) array, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError(f"{int(np.count_nonzero(~np.isfinite(P).all(axis=1)))} points are not finite")
    return P


def _undetermined(shape: str, P: NDArray) -> str:
    """Why the points cannot determine the shape ("" when they can): too few, or all in fewer dimensions than
    the shape needs (a plane or a circle from collinear points, a sphere or a cone from coplanar ones; a
    cylinder from collinear ones: a flat patch is caught after the fit, by its runaway radius)."""
    if len(P) < NEED[shape]:
        return f"a {shape} needs at least {NEED[shape]} points, got {len(P)}"
    s = start.spread(P)
    if s[0] <= 0:
        return "every point is the same point"
    if shape in ("plane", "circle", "cylinder") and s[1] <= FLAT * s[0]:
        return f"the points lie on a line: no {shape} is determined"
    if shape in ("sphere", "cone") and s[2] <= FLAT * s[0]:
        return f"the points lie in a plane: no {shape} is determined"
    return ""


def fit_shape(points: ArrayLike, shape: str, *, method: str = "least-squares") -> ShapeFit:
    """The element ``shape`` fitted to ``points`` ((N, 3), any unit and frame) by ``method``.

    Raises InputError for points that are not finite or not (N, 3), ParameterError for an unknown shape or
    method; returns ``failed`` (with code ``too_few_points`` or ``degenerate``) when the points do not
    determine the shape, never a number that only looks like a fit."""
    if shape not in SHAPES:
        raise ParameterError(f"shape must be one of {', '.join(SHAPES)}, got {shape!r}")
    if method not in METHODS:
        raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    P = _points(points)
    why = _undetermined(shape, P)
    if why:
        code = "too_few_points" if len(P) < NEED[shape] else "degenerate"
        return _failed(shape, method, len(P), code, why)
    params, res = LEAST_SQUARES[shape](P)
    why = _runaway(shape, params, P, res)
    if why:
        return _failed(shape, method, len(P), "degenerate", why)
    if method != "least-squares":
        from scanqc.registration.fit.envelope import chebyshev

        out = chebyshev(P, shape, method, params)
        if isinstance(out, str):
            return _failed(shape, method, len(P), "degenerate", out)
        params, res, form = out
        support, certified = _certificate(P, shape, method, LEAST_SQUARES[shape](P)[0], params, res, form)
        return ShapeFit("ok", shape, method, len(P), "", params, res, form, (), support, certified)
    form = 2 * float(res.max()) if shape == "line" and res.min() >= 0 else float(res.max() - res.min())
    return ShapeFit("ok", shape, method, len(P), parameters=params, residuals=res, form=form)


def _certificate(P: NDArray, shape: str, method: str, lsq: dict, params: dict, res: NDArray, form: float):
    """(the support, whether it certifies the fit): the points on the bounds the optimum touches (both sides of a
    zone, the inner side of an inscribed element, the outer of a circumscribed one), and whether the same fit over
    those points alone reaches the same value: then no other point constrains it."""
    from scanqc.registration.fit.envelope import chebyshev

    span = float(np.ptp(res)) or 1.0
    eps = 1e-5 * span + 1e-12 * float(np.linalg.norm(np.ptp(P, axis=0)))  # the LP's own convergence, with room
    hi, lo = res >= res.max() - eps, res <= res.min() + eps
    radial = shape == "line" and float(res.min()) >= -eps  # a 3-D line's residuals are distances: the far ones bound it
    side = {"minimum-zone": hi if radial else hi | lo, "max-inscribed": lo, "min-circumscribed": hi}[method]
    support = np.flatnonzero(side)
    if len(support) == len(P):  # every point bounds it: the support is the whole set
        return tuple(int(i) for i in support), True
    if len(support) < 2:
        return tuple(int(i) for i in support), False
    again = chebyshev(P[support], shape, method, lsq)
    if isinstance(again, str):
        return tuple(int(i) for i in support), False
    value = (lambda q: q.get("radius", 0.0)) if method != "minimum-zone" else None
    same = (
        abs(again[2] - form) <= 1e-6 * max(form, 1e-300) + 1e-12
        if value is None
        else abs(value(again[0]) - value(params)) <= 1e-6 * max(value(params), 1e-300)
    )
    return tuple(int(i) for i in support), bool(same)


def _runaway(shape: str, params: dict, P: NDArray, res: NDArray) -> str:
    """A least-squares optimum the points do not pin down: a plane or circle whose points lie on a line within
    their scatter (its turn about the line is free), a sphere or cylinder whose curvature over the points is
    below their scatter (a flat patch read as a huge radius), a cone opened flat."""
    s = start.spread(P)
    sigma = float(np.sqrt(np.mean(res**2)))
    if shape in ("plane", "circle") and s[1] <= 2.0 * s[2]:
        return (
            f"the points spread as much across the best {shape} as along it: they do not lie on one, and its "
            "orientation is not determined"
        )
    if shape in ("sphere", "cylinder") and "radius" in params:
        r = params["radius"]
        half = 0.5 * float(np.linalg.norm(np.ptp(P, axis=0)))
        sag = r - np.sqrt(max(r * r - half * half, 0.0)) if r > half else r
        if sag <= 3.0 * sigma:
            return (
                f"the points bend less than their scatter ({sag:.3g} over the patch, residuals {sigma:.3g} RMS): "
                f"they lie on a plane, and no {shape} is determined"
            )
    if shape == "cone" and params["apex_angle_deg"] > 179.9:
        return "the cone opens flat: the points lie on a plane"
    return ""


def _line(P):
    p, d = start.line(P)
    s = start.spread(P)
    w = P - p
    if s[2] <= FLAT * s[0]:  # planar data (a 2-D line): signed distances within the data's plane
        n = np.cross(start.plane(P)[1], d)
        return {"point": p, "direction": d}, w @ (n / np.linalg.norm(n))
    return {"point": p, "direction": d}, np.linalg.norm(w - np.outer(w @ d, d), axis=1)


def _plane(P):
    p, n = start.plane(P)
    return {"point": p, "normal": n}, (P - p) @ n


def _circle(P):
    f = start.circle(P)
    r = f.params["diameter"] / 2
    return {"center": f.params["center"], "normal": f.params["normal"], "diameter": 2 * r, "radius": r}, f.residuals


def _sphere(P):
    f = start.sphere(P)
    r = f.params["diameter"] / 2
    return {"center": f.params["center"], "diameter": 2 * r, "radius": r}, f.residuals


def _cylinder(P):
    f = start.cylinder(P)
    d = f.params["axis_dir"]
    c = P.mean(0)
    q = f.params["axis_point"] + ((c - f.params["axis_point"]) @ d) * d  # the axis point nearest the centroid
    r = f.params["diameter"] / 2
    return {"point": q, "direction": d, "diameter": 2 * r, "radius": r}, f.residuals


def _cone(P):
    p, d, s, alpha, res, _ = start.cone(P)
    return {
        "point": p,
        "direction": d,
        "radius": s / np.cos(alpha),
        "apex_angle_deg": float(np.degrees(2 * alpha)),
    }, res


LEAST_SQUARES = {
    "line": _line,
    "plane": _plane,
    "circle": _circle,
    "sphere": _sphere,
    "cylinder": _cylinder,
    "cone": _cone,
}
