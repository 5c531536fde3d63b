"""The robust fit of a scan against the CAD's own triangles (:func:`fit_to_surface`): exact closest points,
Tukey-weighted point-to-plane Gauss-Newton steps from the ICP core."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.config import FIT_STOP
from scanqc.registration.icp import Pairs, robust_step
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.transforms import Transform, apply, rotation_angle_deg


@dataclass(frozen=True)
class SurfaceFit:
    """Robust point-to-plane fit of the scan against the CAD triangles."""

    iterations: int
    reason: str
    inlier_fraction: float  # share of fit points with non-zero weight at the end
    rms: float  # RMS point-to-plane residual of those inliers
    kernel_scale: float
    n_points: int
    time_s: float


def surface_pairs(surface: Surface, X: NDArray, gate: float) -> tuple[Pairs, int]:
    """Exact closest points on the CAD triangles for moved scan points ``X`` (mesh frame), as ICP
    core pairs (face normals; on a STEP part's analytic faces the exact surface's foot and normal),
    those beyond ``gate`` dropped (and never searched for); also returns how many were queried."""
    c = surface.closest(X, within=gate)
    hit = np.flatnonzero(c["face"] >= 0)
    Xh = X[hit]
    q, normals = surface.exact_feet(Xh, c["q"][hit] + surface.origin, c["face"][hit])
    d = np.linalg.norm(Xh - q, axis=1)
    ok = np.flatnonzero(d < gate)
    return Pairs(Xh[ok], q[ok], normals[ok], d[ok], hit[ok]), len(X)


def fit_to_surface(
    points: NDArray,
    surface: Surface,
    T_init: Transform,
    *,
    gate: float,
    iterations: int = 60,
    max_points: int = 60_000,
    seed: int = 0,
    anneal: float | None = None,
) -> tuple[Transform, SurfaceFit]:
    """Robust point-to-plane ICP of ``points`` against the mesh triangles themselves.

    Each iteration finds every point's closest point on the surface (exact), and takes the ICP
    core's robust Gauss-Newton step (:func:`scanqc.registration.icp.robust_step`) on the Tukey-weighted
    plane residuals; the kernel scale is 4.685 x the residuals' robust sigma (1.4826 MAD), so
    defects that stand out of the noise get no weight and cannot pull the fit. Pairs beyond
    ``gate`` are ignored.

    ``anneal``: the kernel is first held open to at least this scale, halved each iteration down to the
    residuals' own (graduated non-convexity): from a coarse start (a twin's, a nudged pose's) a face still
    off by more than the noise would otherwise get no weight at once; the fit does not stop while the kernel
    is held. The candidates' short fits use it; the first fit from the global alignment does not (it changed
    no outcome there and costs time on large scans).
    """
    t0 = time.perf_counter()
    P = np.asarray(points)
    if len(P) > max_points:
        P = P[np.sort(np.random.default_rng(seed).choice(len(P), max_points, replace=False))]
    T = np.array(T_init, dtype=np.float64)
    ext = float(np.linalg.norm(np.ptp(P, axis=0)))
    reason, it, scale, inl, rms = "max_iterations", 0, gate, 0.0, float("nan")
    for it in range(1, iterations + 1):
        pairs, n = surface_pairs(surface, apply(T, P), gate)
        if len(pairs) < 6:
            reason = "too_few_correspondences"
            break
        floor = 1e-9 * ext if anneal is None else max(1e-9 * ext, anneal * 0.5 ** (it - 1))
        # solve about the surface centre for conditioning
        step = robust_step(pairs, "point_to_plane", kernel="tukey", gate=gate, floor=floor, center=surface.origin)
        held = (
            anneal is not None and floor > 1e-9 * ext and step.scale <= floor * (1 + 1e-9)
        )  # the kernel still held open
        w, r, scale = step.weights, step.residuals, step.scale
        inl = float(np.count_nonzero(w > 0) / n)
        rms = float(np.sqrt(np.average(r * r, weights=w))) if w.sum() > 0 else float("inf")
        T = step.dT @ T
        if (
            not held
            and rotation_angle_deg(step.dT[:3, :3]) < FIT_STOP[1]
            and np.linalg.norm(step.dT[:3, 3]) < FIT_STOP[0] * ext
        ):
            reason = "transform_change"
            break
    fit = SurfaceFit(
        iterations=it,
        reason=reason,
        inlier_fraction=inl,
        rms=rms,
        kernel_scale=scale,
        n_points=len(P),
        time_s=time.perf_counter() - t0,
    )
    return T, fit
