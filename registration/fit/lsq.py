"""Least-squares geometric fits (orthogonal distances), as in ASME B89.4.10 and the NIST Algorithm
Testing System: plane, circle (in a plane), sphere, cylinder, cone.

Each fit minimises the sum of squared orthogonal distances by Gauss-Newton (Levenberg-Marquardt
damping) from a start (the nominal feature), in coordinates centred on the points' centroid; the
result carries the residuals and the parameters' covariance ``sigma^2 (J^T J)^-1`` (``sigma^2`` =
sum of squares / (n - p)), from which each measured value's standard uncertainty follows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError


@dataclass(frozen=True, eq=False)
class Fit:
    kind: str
    params: dict  # in the input frame: see each fit
    residuals: NDArray[np.float64]  # signed orthogonal distances (outward positive for closed shapes)
    sigma: float  # residual standard deviation
    cov: NDArray[np.float64]  # covariance of the internal parameters
    u: dict  # standard uncertainties of the reported parameters (diameter, location, angle)

    @property
    def n(self) -> int:
        return len(self.residuals)


def _basis(d: NDArray) -> tuple[NDArray, NDArray]:
    d = d / np.linalg.norm(d)
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(d, a)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _forward_jacobian(residual, x: NDArray, r: NDArray) -> NDArray:
    h = 1e-7 * np.maximum(1.0, np.abs(x))
    J = np.empty((len(r), len(x)))
    for k in range(len(x)):
        xk = x.copy()
        xk[k] += h[k]
        J[:, k] = (residual(xk) - r) / h[k]
    return J


def gauss_newton(
    residual, x0: NDArray, *, jacobian=None, iterations: int = 50, tol: float = 1e-14
) -> tuple[NDArray, NDArray, NDArray]:
    """Minimise ``sum(residual(x)**2)``: Levenberg-Marquardt with ``jacobian(x)`` (analytic) or a
    forward-difference Jacobian. Returns x, the residuals there and J^T J."""
    x = np.asarray(x0, dtype=np.float64).copy()
    r = residual(x)
    lam = 1e-6
    JtJ = np.eye(len(x))
    for _ in range(iterations):
        J = jacobian(x) if jacobian is not None else _forward_jacobian(residual, x, r)
        JtJ, g = J.T @ J, J.T @ r
        cost = float(r @ r)
        while True:
            step = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-30), -g)
            r_new = residual(x + step)
            if float(r_new @ r_new) <= cost or lam > 1e12:
                break
            lam *= 10.0
        if float(r_new @ r_new) > cost:
            break
        x, r, lam = x + step, r_new, max(lam / 10.0, 1e-12)
        if np.linalg.norm(step) <= tol * (1.0 + np.linalg.norm(x)) or cost - float(r @ r) <= 1e-30 + 1e-16 * cost:
            break
    return x, r, JtJ


def _cov(r: NDArray, JtJ: NDArray) -> tuple[float, NDArray]:
    dof = max(len(r) - JtJ.shape[0], 1)
    sigma = float(np.sqrt(r @ r / dof))
    try:
        inv = np.linalg.inv(JtJ)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(JtJ)
    return sigma, sigma**2 * inv


def _sd(v) -> float:
    """A standard deviation from a variance (0 where round-off makes a degenerate one negative)."""
    return float(np.sqrt(max(float(v), 0.0)))


def _check(P: NDArray, need: int, what: str) -> NDArray:
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < need or not np.all(np.isfinite(P)):
        raise ParameterError(
            f"a {what} fit needs at least {need} finite 3-D points, got {len(P) if P.ndim == 2 else 0}"
        )
    return P


def fit_plane(P: NDArray, *, normal_hint: NDArray | None = None) -> Fit:
    """params: point (the centroid), normal (oriented like ``normal_hint``)."""
    P = _check(P, 3, "plane")
    c = P.mean(0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    n = Vt[2]
    if normal_hint is not None and n @ normal_hint < 0:
        n = -n
    r = (P - c) @ n
    sigma = float(np.sqrt(r @ r / max(len(P) - 3, 1)))
    spread = s[:2] / np.sqrt(len(P))  # RMS extent along the plane's two axes
    u_angle = float(sigma / (np.sqrt(len(P)) * max(spread.min(), 1e-300)))
    cov = np.diag([sigma**2 / len(P), u_angle**2, u_angle**2])
    return Fit(
        "plane", {"point": c, "normal": n}, r, sigma, cov, {"location": sigma / np.sqrt(len(P)), "angle": u_angle}
    )


def fit_circle(P: NDArray, normal: NDArray, center0: NDArray, radius0: float) -> Fit:
    """A circle in the plane through the points' centroid normal to ``normal``:
    params center (3-D), diameter, normal."""
    P = _check(P, 3, "circle")
    c = P.mean(0)
    u, v = _basis(np.asarray(normal, float))
    Q = np.column_stack([(P - c) @ u, (P - c) @ v])
    x0 = np.array([(center0 - c) @ u, (center0 - c) @ v, radius0])

    def jac(x):
        w = Q - x[:2]
        return np.column_stack([-w / np.maximum(np.hypot(w[:, 0], w[:, 1]), 1e-300)[:, None], -np.ones(len(Q))])

    x, r, JtJ = gauss_newton(lambda x: np.hypot(Q[:, 0] - x[0], Q[:, 1] - x[1]) - x[2], x0, jacobian=jac)
    sigma, cov = _cov(r, JtJ)
    center = c + x[0] * u + x[1] * v
    return Fit(
        "circle",
        {"center": center, "diameter": 2 * x[2], "normal": np.asarray(normal, float)},
        r,
        sigma,
        cov,
        {"diameter": 2 * _sd(cov[2, 2]), "location": _sd(cov[0, 0] + cov[1, 1])},
    )


def fit_sphere(P: NDArray, center0: NDArray, radius0: float) -> Fit:
    """params: center, diameter."""
    P = _check(P, 4, "sphere")
    c = P.mean(0)
    Q = P - c

    def jac(x):
        w = Q - x[:3]
        return np.column_stack([-w / np.maximum(np.linalg.norm(w, axis=1), 1e-300)[:, None], -np.ones(len(Q))])

    x, r, JtJ = gauss_newton(
        lambda x: np.linalg.norm(Q - x[:3], axis=1) - x[3], np.r_[np.asarray(center0) - c, radius0], jacobian=jac
    )
    sigma, cov = _cov(r, JtJ)
    return Fit(
        "sphere",
        {"center": x[:3] + c, "diameter": 2 * x[3]},
        r,
        sigma,
        cov,
        {"diameter": 2 * _sd(cov[3, 3]), "location": _sd(np.trace(cov[:3, :3]))},
    )


def _axis_frame(P: NDArray, point0: NDArray, dir0: NDArray):
    d0 = np.asarray(dir0, float) / np.linalg.norm(dir0)
    c = P.mean(0)
    p0 = np.asarray(point0, float)
    p0 = p0 + ((c - p0) @ d0) * d0  # the axis point level with the centroid
    u, v = _basis(d0)
    return c, p0, d0, u, v


def _line(x, p0, d0, u, v):
    d = d0 + x[2] * u + x[3] * v
    d = d / np.linalg.norm(d)
    return p0 + x[0] * u + x[1] * v, d


def fit_cylinder(P: NDArray, axis_point0: NDArray, axis_dir0: NDArray, diameter0: float) -> Fit:
    """params: axis_point (level with the centroid), axis_dir, diameter."""
    P = _check(P, 5, "cylinder")
    c, p0, d0, u, v = _axis_frame(P, axis_point0, axis_dir0)

    def res(x):
        q, d = _line(x, p0 - c, d0, u, v)
        w = (P - c) - q
        return np.linalg.norm(w - np.outer(w @ d, d), axis=1) - x[4]

    def jac(x):  # n: the radial unit vector, t: the height along the axis; dr = -n.dq - t n.dd
        q, d = _line(x, p0 - c, d0, u, v)
        w = (P - c) - q
        t = w @ d
        radial = w - np.outer(t, d)
        n = radial / np.maximum(np.linalg.norm(radial, axis=1), 1e-300)[:, None]
        s = np.linalg.norm(d0 + x[2] * u + x[3] * v)
        du, dv = ((e - (e @ d) * d) / s for e in (u, v))  # d's derivatives along its two tilts
        return np.column_stack([-n @ u, -n @ v, -t * (n @ du), -t * (n @ dv), -np.ones(len(P))])

    x, r, JtJ = gauss_newton(res, np.array([0, 0, 0, 0, diameter0 / 2.0]), jacobian=jac)
    sigma, cov = _cov(r, JtJ)
    q, d = _line(x, p0 - c, d0, u, v)
    return Fit(
        "cylinder",
        {"axis_point": q + c, "axis_dir": d if d @ d0 > 0 else -d, "diameter": 2 * x[4]},
        r,
        sigma,
        cov,
        {"diameter": 2 * _sd(cov[4, 4]), "location": _sd(cov[0, 0] + cov[1, 1]), "angle": _sd(cov[2, 2] + cov[3, 3])},
    )


def fit_cone(P: NDArray, apex0: NDArray, axis_dir0: NDArray, half_angle0: float) -> Fit:
    """params: apex, axis_dir (from the apex into the cone), half_angle (rad). Residual: the
    orthogonal distance to the cone's surface, positive outside."""
    P = _check(P, 6, "cone")
    d0 = np.asarray(axis_dir0, float) / np.linalg.norm(axis_dir0)
    if np.median((P - apex0) @ d0) < 0:
        d0 = -d0
    c = P.mean(0)
    u, v = _basis(d0)
    a0 = np.asarray(apex0, float) - c

    def res(x):
        d = d0 + x[3] * u + x[4] * v
        d = d / np.linalg.norm(d)
        w = (P - c) - (a0 + x[0] * u + x[1] * v + x[2] * d0)
        h = w @ d
        rho = np.linalg.norm(w - np.outer(h, d), axis=1)
        return rho * np.cos(x[5]) - h * np.sin(x[5])

    x, r, JtJ = gauss_newton(res, np.array([0, 0, 0, 0, 0, half_angle0]))
    sigma, cov = _cov(r, JtJ)
    d = d0 + x[3] * u + x[4] * v
    d /= np.linalg.norm(d)
    apex = a0 + x[0] * u + x[1] * v + x[2] * d0 + c
    return Fit(
        "cone",
        {"apex": apex, "axis_dir": d, "half_angle": float(x[5])},
        r,
        sigma,
        cov,
        {"half_angle": _sd(cov[5, 5]), "location": _sd(np.trace(cov[:3, :3])), "angle": _sd(cov[3, 3] + cov[4, 4])},
    )


def axis_distance(P: NDArray, point: NDArray, direction: NDArray) -> NDArray:
    """Distances of points from a line."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    w = np.asarray(P, float) - point
    return np.linalg.norm(w - np.outer(w @ d, d), axis=1)
