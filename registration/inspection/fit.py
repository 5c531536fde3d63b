"""The scan's pose in the CAD frame: the global alignment to the CAD, the robust fit against its triangles,
the search of the part's symmetric twins, and the trust rule on the result (:func:`best_fit`)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.preprocess import random_subset
from scanqc.registration.config import ALIGN_POINTS, FIT_STOP, RECHECK_INLIERS, RECHECK_NOISE
from scanqc.registration.icp import Pairs, kernel_weights, robust_step
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.pairwise.pipeline import align
from scanqc.registration.result import RegistrationResult
from scanqc.registration.transforms import (
    Transform,
    apply,
    as_transform,
    make_transform,
    pose_error,
    rotation_angle_deg,
)
from scanqc.registration.verify import Agreement, Trust, verify

if TYPE_CHECKING:
    from scanqc.registration.inspection.config import InspectConfig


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
    no outcome of bench/battery.py there and cost ~0.15 s at 10 M points).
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


def _robust_score(P: NDArray, surface: Surface, T: Transform, scale: float, gate: float) -> float:
    """Mean Tukey weight (fixed scale) of the plane residuals: comparable across candidate poses."""
    pairs, n = surface_pairs(surface, apply(T, P), gate)
    return float(kernel_weights(pairs.residuals("point_to_plane"), "tukey", scale).sum() / max(n, 1))


def _score_of(cands, T) -> float:
    return next(s for _, Tc, _, s in cands if Tc is T)


def resolve_symmetry(
    P: NDArray,
    surface: Surface,
    T: Transform,
    fit: SurfaceFit,
    *,
    gate: float,
    config: InspectConfig,
    seed: int = 0,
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
        Tq, fq = fit_to_surface(
            probe, surface, T_start, gate=gate, iterations=10, max_points=3000, seed=seed, anneal=gate / 3
        )
        if _robust_score(probe, surface, Tq, scale, gate) < 0.8 * best_probe[0]:
            return Tq, fq, _robust_score(sub, surface, Tq, scale, gate)
        Tk, fk = fit_to_surface(sub, surface, Tq, gate=gate, iterations=40, max_points=10000, seed=seed)
        return Tk, fk, _robust_score(sub, surface, Tk, scale, gate)

    best_probe = [_robust_score(probe, surface, T, scale, gate)]
    cands = [("as fitted", T, fit, _robust_score(sub, surface, T, scale, gate))]
    flips = [
        make_transform(None, c) @ make_transform(2 * np.outer(a, a) - np.eye(3)) @ make_transform(None, -c)
        for a in axes
    ]
    # Search the half-turns from the best pose so far, and again from any better one (a first fit
    # that is only near a twin lands, after one turn, near another twin rather than on the truth).
    frontier, label = T, "as fitted"
    for _round in range(3):
        found = []
        starts = [
            (
                f"{label} + half-turn about principal axis {k + 1}"
                if label != "as fitted"
                else f"half-turn about principal axis {k + 1}",
                Fk @ frontier,
            )
            for k, Fk in enumerate(flips)
            if not label.endswith(f"half-turn about principal axis {k + 1}")
        ]  # (that turn again: back where it came from)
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
    ext = float(np.linalg.norm(np.ptp(V, axis=0)))
    if name != "as fitted":  # another pose fits better: refine it fully
        Tb, fb = fit_to_surface(
            P, surface, Tb, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed
        )
        rot, trans = pose_error(Tb, T)
        if rot > 0.05 or trans > 1e-3 * ext:  # (else the same pose, refined a little further: nothing to say)
            why = (
                "the first fit had settled in a symmetric twin pose"
                if name.startswith("half-turn")
                else "the first fit was not the best pose"
            )
            info["message"] = (
                f"{why}; {name} fits better (score {sb:.3f} against {_score_of(cands, T):.3f}) and was kept"
            )
    info["score"] = sb
    for n2, T2, _, s2 in cands[1:]:
        rot, trans = pose_error(T2, Tb)
        if rot > 1.0 or trans > 0.01 * ext:  # the best-scoring pose that differs from the chosen one
            info["runner_up"] = {"pose": n2, "score": s2}
            if s2 >= config.symmetry_ratio * sb:
                info["ambiguous"] = True
                info["message"] = (
                    f"ambiguous: the part is (nearly) symmetric and another pose ({n2}) fits as well as the chosen one "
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


def best_fit(
    P: NDArray, surface: Surface, *, config: InspectConfig, T_init: Transform | None, seed: int, say
) -> BestFit:
    """Global alignment to the CAD (skipped with ``T_init``), the robust surface fit, the symmetric-twin
    search (never with a given orientation: it is the datum), then the trust rule on the fit."""
    t0 = time.perf_counter()
    cad = surface.mesh
    given = None
    if T_init is None:
        A = P if len(P) <= ALIGN_POINTS else P[random_subset(len(P), ALIGN_POINTS, seed)]
        seen = A  # (every point of the subset, strays included: A may lose its isolated points below)
        n_all = len(A)
        say("align", 0.04, "checking whether the scan already lies on the CAD as given")
        given = _as_given(P, A, surface, config=config, seed=seed)
        if given is not None:
            say("fit", 0.55, "the scan already lies on the CAD: fitted where it lies, no global alignment")
    if T_init is None and given is None:
        say("align", 0.05, "global alignment to the CAD")
        alignment = align(
            A, cad, config=config.align, seed=seed, on_progress=lambda st, f, m: say("align", 0.05 + 0.45 * f, m)
        )
        if not alignment.ok:  # stray points in the air around the part can outweigh its surface at the global voxel
            A, alignment = _without_strays(A, cad, config, seed, alignment, say)
        T0, gate = alignment.T_target_source, 3 * alignment.inlier_distance
    elif T_init is None:
        alignment, (T0, gate, T, fit) = None, given
    else:
        alignment = None
        T0, gate = as_transform(T_init, name="T_init"), given_gate(cad)
    align_s = time.perf_counter() - t0
    others = _undecided(alignment)
    if alignment is not None and not alignment.ok and not others:
        trust = Trust(trusted=False, problems=(f"alignment to the CAD failed: {alignment.reason}",))
        return BestFit(T=T0, trust=trust, alignment=alignment, surface=None, symmetry={}, align_s=align_s)
    if given is None:
        say("fit", 0.55, "robust fit against the CAD surface")
        T, fit = fit_to_surface(
            P, surface, T0, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed
        )
    symmetry: dict = {}
    wider: tuple = ()
    air = _air_share(seen) if T_init is None and fit.inlier_fraction < RECHECK_INLIERS else 0.0
    doubt = _doubt(fit, A, air) if T_init is None else None
    if doubt:
        say("fit", 0.6, f"{doubt}: searching other poses")
        wider = _more_starts(A, cad, config, seed) + _nudges(T, surface, gate) + _face_turns(T, surface)
    if T_init is None:
        say("fit", 0.65, "checking the part's symmetric poses")
        T, fit, symmetry = resolve_symmetry(
            P, surface, T, fit, gate=gate, config=config, seed=seed, others=others + wider
        )
        if doubt and not symmetry.get("ambiguous"):
            T, fit, symmetry = _search_again(
                P, A, surface, T, fit, symmetry, gate=gate, config=config, seed=seed, say=say, air=air
            )
            still = _doubt(fit, A, air)
            if still:
                symmetry = _doubtful(symmetry, still)
        if len(A) < n_all:
            symmetry["alignment_without_strays"] = (
                f"the global alignment failed with every point and was run again without {n_all - len(A):,} isolated "
                f"points (of {n_all:,}; under 4 others within four point spacings); the fit and the deviation map "
                "keep them"
            )
        if given is not None:
            symmetry["as_given"] = (
                "the scan already lay on the CAD surface as given (in the CAD's frame): the global "
                "alignment was skipped; the fit, the doubt rule and the twin-pose search ran as always"
            )
        if others and not symmetry.get("ambiguous"):
            symmetry["alignment_undecided"] = (
                "the global alignment could not tell two poses apart on points sampled from the CAD "
                f"({alignment.reason}); the fit against the CAD's own surface told them apart"
            )
    if symmetry.get("ambiguous"):
        trust = Trust(trusted=False, problems=(symmetry["message"],))
    else:
        # the Tukey kernel already bounds the fit's residuals: the overlap is what is judged
        agreement = Agreement(
            fitness=fit.inlier_fraction, overlap=float("nan"), rmse=fit.rms, plane_rmse=fit.rms, tau=gate
        )
        trust = verify(
            agreement,
            min_fitness=config.min_fit_inliers,
            max_plane_rmse_ratio=None,
            points="the scan's points",
            of="the CAD surface",
            hint=": wrong part, wrong units or no overlap",
        )
    return BestFit(T=T, trust=trust, alignment=alignment, surface=fit, symmetry=symmetry, align_s=align_s)


AS_GIVEN_NEAR = (
    0.9  # the share of a probe of the scan as given within 1 % of the CAD's diagonal for the fit to be tried
)


def given_gate(cad) -> float:
    """The fit's gate from a given start pose (T_init, or the scan as given): 5 % of the CAD's diagonal."""
    return 0.05 * float(np.linalg.norm(np.ptp(cad.vertices, axis=0)))


def _as_given(P: NDArray, A: NDArray, surface: Surface, *, config: InspectConfig, seed: int):
    """(identity, gate, pose, fit) when the scan already lies on the CAD as given (exported in the CAD's frame, a
    re-inspection): a probe of it mostly within 1 % of the diagonal of the surface, and the fit from there beyond
    the doubt rule's reach; else None (the global alignment runs, as for any scan). A pose that fits that well
    is the one the global alignment would refine to, or a twin of it, which the twin search after still sees."""
    gate = given_gate(surface.mesh)
    rng = np.random.default_rng(seed)
    probe = A if len(A) <= 2000 else A[rng.choice(len(A), 2000, replace=False)]
    near = surface.closest(probe, within=0.2 * gate)["face"] >= 0
    if near.mean() < AS_GIVEN_NEAR:
        return None
    T, fit = fit_to_surface(
        P, surface, np.eye(4), gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed
    )
    air = _air_share(A) if fit.inlier_fraction < RECHECK_INLIERS else 0.0
    return None if _doubt(fit, A, air) else (np.eye(4), gate, T, fit)


def _search_again(
    P,
    A,
    surface: Surface,
    T: Transform,
    fit: SurfaceFit,
    symmetry: dict,
    *,
    gate,
    config,
    seed,
    say,
    air: float = 0.0,
    rounds: int = 4,
):
    """More rounds of nudges and face half-turns from the pose the search kept, while that one is still doubtful
    and each round finds a better one (a nudge can land in the next local minimum, a step short of the truth; a
    wider search's pose can be a twin of it; a scan of a plate with a row of holes can sit a few steps off), up to
    ``rounds``; the rounds' messages joined."""
    for _ in range(rounds):
        doubt = _doubt(fit, A, air)
        if not doubt:
            break
        say("fit", 0.68, f"{doubt}: searching again around the best pose so far")
        T2, fit2, sym2 = resolve_symmetry(
            P,
            surface,
            T,
            fit,
            gate=gate,
            config=config,
            seed=seed,
            others=_nudges(T, surface, gate) + _face_turns(T, surface),
        )
        if sym2.get("ambiguous") or "message" not in sym2:
            break  # nothing better (or no telling): the search's pose and words so far
        joined = "; then ".join(
            m
            for m in (symmetry.get("message"), sym2["message"].replace("the first fit was not the best pose; ", ""))
            if m
        )
        T, fit, symmetry = (
            T2,
            fit2,
            {**sym2, "candidates": symmetry.get("candidates", []) + sym2["candidates"], "message": joined},
        )
    return T, fit, symmetry


DOUBT_RATIO = 0.95  # a pose left doubtful by every search, with a different one within 5 % of its score: ambiguous


def _doubtful(symmetry: dict, still: str) -> dict:
    """The searches' last word on a pose they left doubtful: ambiguous when a different pose scores within
    ``DOUBT_RATIO`` of it (on a nearly symmetric part a search that never reached the truth walks between
    such poses: picking one would report a wrong map as the part's), else kept, with the doubt said."""
    best, other = symmetry.get("score"), symmetry.get("runner_up")
    if best and other and other["score"] >= DOUBT_RATIO * best:
        return {
            **symmetry,
            "ambiguous": True,
            "message": (
                f"ambiguous: no pose found fits the part well (the best still has {still}) and another pose "
                f"({other['pose']}) fits nearly as well ({other['score']:.4f} vs {best:.4f}); give the part's "
                "orientation "
                "(an initial transform)"
            ),
        }
    return {
        **symmetry,
        "still_doubtful": (
            f"the best pose found still has {still}: a defect that large, the wrong part, "
            "or a pose no search found (check the map, or give the pose with --init)"
        ),
    }


AIR_MOST = 0.10  # the largest share of strays the doubt rule discounts: beyond it the "strays" are the scan itself


def _isolated(A: NDArray) -> NDArray[np.bool_]:
    """The scan's points scattered in the air: :func:`preprocess.isolated_points` at four times its spacing."""
    from scanqc.registration.cloud.preprocess import isolated_points, measure_spacing

    return isolated_points(A, 4.0 * measure_spacing(A)) if len(A) > 1 else np.zeros(len(A), bool)


def _air_share(A: NDArray) -> float:
    """The share of the points scattered in the air (stray returns, which no pose puts on the surface; a
    property of the scan, whatever the pose), at most ``AIR_MOST`` (a scan of very uneven density could
    otherwise call its sparse parts strays and silence the doubt rule)."""
    return min(float(_isolated(A).mean()), AIR_MOST) if len(A) else 0.0


def _doubt(fit: SurfaceFit, A: NDArray, air: float = 0.0) -> str | None:
    """Why the first fit is not to be trusted without a wider search, or None: more than 3 % of the points
    off the surface, or residuals far above the scan's own noise (a wrong pose whose residuals all fit
    inside a widened kernel: a one-sided scan 0.7 deg off, sigma 0.33 mm against 0.02 mm of noise). ``air``: the
    share of the points isolated in the air (strays), which the first rule does not count: 3 % of them sent
    every such scan through the wide search, 10-40 s on a STEP part, for nothing."""
    on = min(1.0, fit.inlier_fraction / max(1.0 - air, 1e-9))
    if on < RECHECK_INLIERS:
        return f"only {fit.inlier_fraction:.0%} of the points on the surface" + (
            f" ({on:.0%} of those not isolated in the air)" if air > 0 else ""
        )
    from scanqc.registration.cloud.preprocess import roughness

    # (a noise-free scan, points sampled on planes, has no roughness at all: its noise is taken as the arithmetic's)
    sigma, noise = fit.kernel_scale / 4.685, max(roughness(A), 1e-7 * float(np.linalg.norm(np.ptp(A, axis=0))), 1e-300)
    if sigma > RECHECK_NOISE * noise:
        return f"fit residuals (sigma {sigma:.3g}) {sigma / noise:.0f}x the scan's own noise ({noise:.3g})"
    return None


def _without_strays(A: NDArray, cad, config: InspectConfig, seed: int, first: RegistrationResult, say):
    """(points, alignment) again without the isolated points (:func:`preprocess.isolated_points` at four
    times the scan's spacing), when there are any; else the first alignment as it was. The fit and the
    deviation map keep every point: strays are part of what was scanned, only the alignment skips them."""
    stray = _isolated(A)
    if not stray.any() or stray.mean() > 0.5:
        return A, first
    say("align", 0.3, f"again without {int(stray.sum()):,} isolated points")
    kept = A[~stray]
    return kept, align(
        kept, cad, config=config.align, seed=seed, on_progress=lambda st, f, m: say("align", 0.3 + 0.2 * f, m)
    )


def _more_starts(A: NDArray, cad, config: InspectConfig, seed: int) -> tuple:
    """Start poses from a wider global search (every hypothesis run, a new seed), for a fit that leaves many
    points off the surface: a scan of one side can match a wrong pose on a large face, and the first
    search's runs may agree on it. Every distinct hypothesis is a candidate for :func:`resolve_symmetry`,
    which refits each against the CAD's triangles and keeps the one the surface prefers."""
    from dataclasses import replace

    from scanqc.registration.pairwise.pipeline import global_poses, mesh_spacing, prepare

    cfg = replace(config.align, hypotheses=2 * config.align.hypotheses, agreeing_hypotheses=2 * config.align.hypotheses)
    src = prepare(A, config=cfg, name="scan")
    tgt = prepare(cad, config=cfg, name="CAD", spacing_hint=mesh_spacing(src, cfg))
    poses = global_poses(src, tgt, config=cfg, seed=seed + 1)
    return tuple((f"a wider global search's pose {k + 1}", T) for k, T in enumerate(poses))


def _nudges(T: Transform, surface: Surface, gate: float) -> tuple:
    """The fitted pose moved by a ninth and a third of the gate along and against each principal axis of the
    CAD: starts for a fit that settled in a local minimum next to the truth (closest points on the wrong one of
    two parallel faces hold it there even with a wide kernel: a one-sided scan of a stepped part sat 1.9 mm
    off, 10 % of its points off the surface)."""
    V = surface.mesh.vertices
    _, _, axes = np.linalg.svd(V - V.mean(0), full_matrices=False)
    return tuple(
        (f"the fitted pose moved {sign * k:+.3g} along principal axis {i + 1}", make_transform(None, sign * k * a) @ T)
        for k in (gate / 9, gate / 3)
        for i, a in enumerate(axes)
        for sign in (1.0, -1.0)
    )


def _face_turns(T: Transform, surface: Surface, most: int = 6) -> tuple:
    """Half-turns of the fitted pose about the CAD's main face directions (the normals of its largest triangles,
    up to ``most`` at least 10 deg apart, through its area centroid): the twins a scan that sees only part of
    the part can fit, which the principal axes miss (an angle block's face normal lay 5 deg off its first
    principal axis, and the refit from that half-turn went elsewhere)."""
    V, F = surface.mesh.vertices, surface.mesh.faces
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = np.linalg.norm(n, axis=1)
    c = (V[F].mean(axis=1) * area[:, None]).sum(0) / max(float(area.sum()), 1e-300)
    axes: list = []
    for i in np.argsort(-area)[:20_000]:
        d = n[i] / max(float(area[i]), 1e-300)
        if area[i] > 0 and all(abs(float(d @ a)) < np.cos(np.radians(10.0)) for a in axes):
            axes.append(d)
            if len(axes) == most:
                break
    return tuple(
        (
            f"a half-turn about face direction {k + 1}",
            make_transform(None, c) @ make_transform(2 * np.outer(a, a) - np.eye(3)) @ make_transform(None, -c) @ T,
        )
        for k, a in enumerate(axes)
    )


def _undecided(alignment: RegistrationResult | None) -> tuple:
    """The other pose, as a (name, pose) candidate, when the global alignment's only doubt was between two
    poses it refined alike on points sampled from the CAD: the fit against the CAD's triangles is the finer
    judge of those (:func:`resolve_symmetry` compares them; it still refuses when they fit alike)."""
    if alignment is None or alignment.ok or alignment.runner_up is None:
        return ()
    if not alignment.diagnostics.get("checks", {}).get("only_ambiguous"):
        return ()
    return (("global alignment's runner-up", alignment.runner_up),)
