"""The scan's pose in the CAD frame: the global alignment to the CAD, the robust fit against its triangles,
the search of the part's symmetric twins, and the trust rule on the result (:func:`best_fit`)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .config import ALIGN_POINTS, FIT_STOP
from .deviation import Surface
from .icp import Pairs, kernel_weights, robust_step
from .pipeline import align
from .preprocess import random_subset
from .result import RegistrationResult
from .transforms import Transform, apply, as_transform, make_transform, pose_error, rotation_angle_deg
from .verify import Agreement, Trust, verify

if TYPE_CHECKING:
    from .inspect import InspectConfig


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
    those beyond ``gate`` dropped; also returns how many were queried."""
    c = surface.closest(X)
    q, normals = surface.exact_feet(X, c["q"] + surface.origin, c["face"])
    d = np.linalg.norm(X - q, axis=1)
    ok = np.flatnonzero(d < gate)
    return Pairs(X[ok], q[ok], normals[ok], d[ok], ok), len(X)


def fit_to_surface(
    points: NDArray, surface: Surface, T_init: Transform, *, gate: float, iterations: int = 60, max_points: int = 60_000,
    seed: int = 0,
) -> tuple[Transform, SurfaceFit]:
    """Robust point-to-plane ICP of ``points`` against the mesh triangles themselves.

    Each iteration finds every point's closest point on the surface (exact), and takes the ICP
    core's robust Gauss-Newton step (:func:`registration.icp.robust_step`) on the Tukey-weighted
    plane residuals; the kernel scale is 4.685 x the residuals' robust sigma (1.4826 MAD), so
    defects that stand out of the noise get no weight and cannot pull the fit. Pairs beyond
    ``gate`` are ignored.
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
        # solve about the surface centre for conditioning
        step = robust_step(pairs, "point_to_plane", kernel="tukey", gate=gate, floor=1e-9 * ext, center=surface.origin)
        w, r, scale = step.weights, step.residuals, step.scale
        inl = float(np.count_nonzero(w > 0) / n)
        rms = float(np.sqrt(np.average(r * r, weights=w))) if w.sum() > 0 else float("inf")
        T = step.dT @ T
        if rotation_angle_deg(step.dT[:3, :3]) < FIT_STOP[1] and np.linalg.norm(step.dT[:3, 3]) < FIT_STOP[0] * ext:
            reason = "transform_change"
            break
    fit = SurfaceFit(iterations=it, reason=reason, inlier_fraction=inl, rms=rms, kernel_scale=scale, n_points=len(P),
                     time_s=time.perf_counter() - t0)
    return T, fit


def _robust_score(P: NDArray, surface: Surface, T: Transform, scale: float, gate: float) -> float:
    """Mean Tukey weight (fixed scale) of the plane residuals: comparable across candidate poses."""
    pairs, n = surface_pairs(surface, apply(T, P), gate)
    return float(kernel_weights(pairs.residuals("point_to_plane"), "tukey", scale).sum() / max(n, 1))


def _score_of(cands, T) -> float:
    return next(s for _, Tc, _, s in cands if Tc is T)


def resolve_symmetry(
    P: NDArray, surface: Surface, T: Transform, fit: SurfaceFit, *, gate: float, config: InspectConfig, seed: int = 0,
    others: tuple = (),
) -> tuple[Transform, SurfaceFit, dict]:
    """Machined parts are often nearly symmetric (a plate with holes looks the same turned over), and a
    fit can settle in the twin pose, where only the asymmetric features disagree. Try the three
    half-turns about the CAD's principal axes (and the ``others``: (name, start pose) pairs, such as the
    pose the global alignment could not tell from the best), refit each, keep the pose the robust score
    prefers, and report when two different poses cannot be told apart."""
    V = surface.mesh.vertices
    C = surface.mesh.sample_points(float(np.sqrt(surface.mesh.area / 20000)), seed=seed, max_points=20000).points
    c = C.mean(0)
    _, _, axes = np.linalg.svd(C - c, full_matrices=False)
    rng = np.random.default_rng(seed)
    sub = P if len(P) <= 10000 else P[rng.choice(len(P), 10000, replace=False)]
    probe = sub if len(sub) <= 3000 else sub[rng.choice(len(sub), 3000, replace=False)]
    scale = max(fit.kernel_scale, 1e-12)

    def refit(T_start):
        """A short fit on a small subset first; only candidates that come close to the best so far
        are refined on the larger subset (a wrong turn usually scores far lower at once)."""
        Tq, fq = fit_to_surface(probe, surface, T_start, gate=gate, iterations=10, max_points=3000, seed=seed)
        if _robust_score(probe, surface, Tq, scale, gate) < 0.8 * best_probe[0]:
            return Tq, fq, _robust_score(sub, surface, Tq, scale, gate)
        Tk, fk = fit_to_surface(sub, surface, Tq, gate=gate, iterations=40, max_points=10000, seed=seed)
        return Tk, fk, _robust_score(sub, surface, Tk, scale, gate)

    best_probe = [_robust_score(probe, surface, T, scale, gate)]
    cands = [("as fitted", T, fit, _robust_score(sub, surface, T, scale, gate))]
    flips = [make_transform(None, c) @ make_transform(2 * np.outer(a, a) - np.eye(3)) @ make_transform(None, -c) for a in axes]
    # Search the half-turns from the best pose so far, and again from any better one (a first fit
    # that is only near a twin lands, after one turn, near another twin rather than on the truth).
    frontier, label = T, "as fitted"
    for _round in range(3):
        found = []
        starts = [(f"{label} + half-turn about principal axis {k + 1}" if label != "as fitted" else
                   f"half-turn about principal axis {k + 1}", Fk @ frontier) for k, Fk in enumerate(flips)]
        for name, T_start in starts + (list(others) if _round == 0 else []):
            Tk, fk, sk = refit(T_start)
            found.append((name, Tk, fk, sk))
            best_probe[0] = max(best_probe[0], _robust_score(probe, surface, Tk, scale, gate))
        cands += found
        cands.sort(key=lambda x: -x[3])
        if cands[0][1] is frontier or all(x[3] <= _score_of(cands, frontier) + 1e-12 for x in found):
            break
        label, frontier = cands[0][0], cands[0][1]
    name, Tb, fb, sb = cands[0]
    info: dict = {"candidates": [{"pose": n, "score": s} for n, _, _, s in cands]}
    if name != "as fitted":  # a twin pose fits better: refine it fully
        Tb, fb = fit_to_surface(P, surface, Tb, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed)
        info["message"] = f"the first fit had settled in a symmetric twin pose; {name} fits better and was kept"
    ext = float(np.linalg.norm(np.ptp(V, axis=0)))
    for n2, T2, _, s2 in cands[1:]:
        rot, trans = pose_error(T2, Tb)
        if (rot > 1.0 or trans > 0.01 * ext) and s2 >= config.symmetry_ratio * sb:
            info["ambiguous"] = True
            info["message"] = (
                f"ambiguous: the part is (nearly) symmetric and the {n2} pose fits as well as the chosen one "
                f"({s2:.4f} vs {sb:.4f}); give the part's orientation (an initial transform)"
            )
            break
    return Tb, fb, info


@dataclass(frozen=True, eq=False)
class BestFit:
    """The pose of the scan in the CAD frame and how it was reached and judged."""

    T: Transform
    trust: Trust
    alignment: RegistrationResult | None
    surface: SurfaceFit | None
    symmetry: dict
    align_s: float


def best_fit(P: NDArray, surface: Surface, *, config: InspectConfig, T_init: Transform | None, seed: int, say) -> BestFit:
    """Global alignment to the CAD (skipped with ``T_init``), the robust surface fit, the symmetric-twin
    search (never with a given orientation: it is the datum), then the trust rule on the fit."""
    t0 = time.perf_counter()
    cad = surface.mesh
    if T_init is None:
        say("align", 0.05, "global alignment to the CAD")
        A = P if len(P) <= ALIGN_POINTS else P[random_subset(len(P), ALIGN_POINTS, seed)]
        alignment = align(A, cad, config=config.align, seed=seed, on_progress=lambda st, f, m: say("align", 0.05 + 0.45 * f, m))
        T0, gate = alignment.T_target_source, 3 * alignment.inlier_distance
    else:
        alignment = None
        T0, gate = as_transform(T_init, name="T_init"), 0.05 * float(np.linalg.norm(np.ptp(cad.vertices, axis=0)))
    align_s = time.perf_counter() - t0
    others = _undecided(alignment)
    if alignment is not None and not alignment.ok and not others:
        trust = Trust(trusted=False, problems=(f"alignment to the CAD failed: {alignment.reason}",))
        return BestFit(T=T0, trust=trust, alignment=alignment, surface=None, symmetry={}, align_s=align_s)
    say("fit", 0.55, "robust fit against the CAD surface")
    T, fit = fit_to_surface(P, surface, T0, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed)
    symmetry: dict = {}
    if T_init is None:
        say("fit", 0.65, "checking the part's symmetric poses")
        T, fit, symmetry = resolve_symmetry(P, surface, T, fit, gate=gate, config=config, seed=seed, others=others)
        if others and not symmetry.get("ambiguous"):
            symmetry["alignment_undecided"] = (
                "the global alignment could not tell two poses apart on points sampled from the CAD "
                f"({alignment.reason}); the fit against the CAD's own surface told them apart")
    if symmetry.get("ambiguous"):
        trust = Trust(trusted=False, problems=(symmetry["message"],))
    else:
        # the Tukey kernel already bounds the fit's residuals: the overlap is what is judged
        agreement = Agreement(fitness=fit.inlier_fraction, overlap=float("nan"), rmse=fit.rms, plane_rmse=fit.rms, tau=gate)
        trust = verify(agreement, min_fitness=config.min_fit_inliers, max_plane_rmse_ratio=None,
                       points="the scan's points", of="the CAD surface", hint=": wrong part, wrong units or no overlap")
    return BestFit(T=T, trust=trust, alignment=alignment, surface=fit, symmetry=symmetry, align_s=align_s)


def _undecided(alignment: RegistrationResult | None) -> tuple:
    """The other pose, as a (name, pose) candidate, when the global alignment's only doubt was between two
    poses it refined alike on points sampled from the CAD: the fit against the CAD's triangles is the finer
    judge of those (:func:`resolve_symmetry` compares them; it still refuses when they fit alike)."""
    if alignment is None or alignment.ok or alignment.runner_up is None:
        return ()
    if not alignment.diagnostics.get("checks", {}).get("only_ambiguous"):
        return ()
    return (("global alignment's runner-up", alignment.runner_up),)

