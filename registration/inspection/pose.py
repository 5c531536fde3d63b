"""The scan's pose in the CAD frame (:func:`best_fit`): the global alignment to the CAD (or the scan as given,
or a given start pose), the robust fit against its triangles (:mod:`.fit`), the search of other poses when the
fit leaves a doubt or the part is symmetric (:mod:`.symmetry`), and the trust rule on the result."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.preprocess import isolated_points, measure_spacing, random_subset, roughness
from scanqc.registration.config import ALIGN_POINTS, RECHECK_INLIERS, RECHECK_NOISE
from scanqc.registration.errors import Problem
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.inspection.fit import SurfaceFit, fit_to_surface
from scanqc.registration.inspection.symmetry import PoseSearch, Start, doubtful, resolve_symmetry, then
from scanqc.registration.pairwise.pipeline import align, global_poses, mesh_spacing, prepare
from scanqc.registration.pairwise.result import RegistrationResult
from scanqc.registration.pairwise.verify import Agreement, Trust, verify
from scanqc.registration.transforms import Transform, as_transform, make_transform

if TYPE_CHECKING:
    from scanqc.registration.inspection.config import InspectConfig


@dataclass(frozen=True, eq=False)
class BestFit:
    """The pose of the scan in the CAD frame and how it was reached and judged."""

    T: Transform
    trust: Trust
    alignment: RegistrationResult | None
    surface: SurfaceFit | None
    symmetry: PoseSearch
    align_s: float


@dataclass(frozen=True, eq=False)
class _Start:
    """Where the fit starts from: the alignment's subset of the scan (``A``; ``seen``: before strays were set
    aside, ``n_all`` points), and the global alignment's pose, or the scan's own pose and fit as given."""

    A: NDArray
    seen: NDArray
    alignment: RegistrationResult | None
    T0: Transform
    gate: float
    given: tuple | None = None  # (T, fit) when the scan already lay on the CAD


def best_fit(
    P: NDArray, surface: Surface, *, config: InspectConfig, T_init: Transform | None, seed: int, say
) -> BestFit:
    """Global alignment to the CAD (skipped with ``T_init``), the robust surface fit, the symmetric-twin
    search (never with a given orientation: it is the datum), then the trust rule on the fit."""
    t0 = time.perf_counter()
    if T_init is not None:
        T0, gate = as_transform(T_init, name="T_init"), given_gate(surface.mesh)
        align_s = time.perf_counter() - t0
        T, fit = _fit(P, surface, T0, gate, config, seed, say)
        return BestFit(T, _judge_fit(fit, gate, config), None, fit, PoseSearch(), align_s)
    start = _start(P, surface, config, seed, say)
    align_s = time.perf_counter() - t0
    others = _undecided(start.alignment)
    alignment = start.alignment
    if alignment is not None and not alignment.ok and not others:
        problem = Problem(
            "alignment_failed",
            f"alignment to the CAD failed: {alignment.reason}",
            {"codes": [q.code for q in alignment.problems]},
        )
        return BestFit(start.T0, Trust(trusted=False, problems=(problem,)), alignment, None, PoseSearch(), align_s)
    T, fit = start.given if start.given is not None else _fit(P, surface, start.T0, start.gate, config, seed, say)
    T, fit, search = _search_poses(P, surface, T, fit, start, others, config, seed, say)
    trust = (
        Trust(trusted=False, problems=(search.finding,)) if search.ambiguous else _judge_fit(fit, start.gate, config)
    )
    return BestFit(T, trust, alignment, fit, search, align_s)


def _start(P: NDArray, surface: Surface, config: InspectConfig, seed: int, say) -> _Start:
    """The scan as given when it already lies on the CAD, else the global alignment to the CAD (again without
    stray points when it fails with them)."""
    A = P if len(P) <= ALIGN_POINTS else P[random_subset(len(P), ALIGN_POINTS, seed)]
    say("align", 0.04, "checking whether the scan already lies on the CAD as given")
    given = _as_given(P, A, surface, config=config, seed=seed)
    if given is not None:
        say("fit", 0.55, "the scan already lies on the CAD: fitted where it lies, no global alignment")
        T0, gate, T, fit = given
        return _Start(A, A, None, T0, gate, given=(T, fit))
    say("align", 0.05, "global alignment to the CAD")
    cad = surface.mesh
    alignment = align(
        A, cad, config=config.align, seed=seed, on_progress=lambda st, f, m: say("align", 0.05 + 0.45 * f, m)
    )
    seen = A  # (every point of the subset, strays included: A may lose its isolated points below)
    if not alignment.ok:  # stray points in the air around the part can outweigh its surface at the global voxel
        A, alignment = _without_strays(A, cad, config, seed, alignment, say)
    return _Start(A, seen, alignment, alignment.T_target_source, 3 * alignment.inlier_distance)


def _fit(P: NDArray, surface: Surface, T0: Transform, gate: float, config: InspectConfig, seed: int, say):
    say("fit", 0.55, "robust fit against the CAD surface")
    return fit_to_surface(
        P, surface, T0, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed
    )


def _judge_fit(fit: SurfaceFit, gate: float, config: InspectConfig) -> Trust:
    """The trust rule on the fit: the Tukey kernel already bounds its residuals, so the overlap is what is judged."""
    agreement = Agreement(fitness=fit.inlier_fraction, overlap=float("nan"), rmse=fit.rms, plane_rmse=fit.rms, tau=gate)
    return verify(
        agreement,
        min_fitness=config.min_fit_inliers,
        max_plane_rmse_ratio=None,
        points="the scan's points",
        of="the CAD surface",
        hint=": wrong part, wrong units or no overlap",
    )


def _search_poses(P, surface: Surface, T, fit: SurfaceFit, start: _Start, others: tuple, config, seed: int, say):
    """The symmetric-twin search, widened when the fit leaves a doubt (a wider global search, nudges, face
    half-turns) and repeated while it improves; the notes on how the pose was reached."""
    A, gate = start.A, start.gate
    air = _air_share(start.seen) if fit.inlier_fraction < RECHECK_INLIERS else 0.0
    doubt = _doubt(fit, A, air)
    wider: tuple = ()
    if doubt:
        say("fit", 0.6, f"{doubt}: searching other poses")
        wider = _more_starts(A, surface.mesh, config, seed) + _nudges(T, surface, gate) + _face_turns(T, surface)
    say("fit", 0.65, "checking the part's symmetric poses")
    T, fit, search = resolve_symmetry(P, surface, T, fit, gate=gate, config=config, seed=seed, others=others + wider)
    if doubt and not search.ambiguous:
        T, fit, search = _search_again(
            P, A, surface, T, fit, search, gate=gate, config=config, seed=seed, say=say, air=air
        )
        still = _doubt(fit, A, air)
        if still:
            search = doubtful(search, still)
    return T, fit, _notes(search, start, others)


def _notes(search: PoseSearch, start: _Start, others: tuple) -> PoseSearch:
    n_all, n = len(start.seen), len(start.A)
    if n < n_all:
        search = search.with_note(
            "strays_set_aside",
            f"the global alignment failed with every point and was run again without {n_all - n:,} isolated "
            f"points (of {n_all:,}; under 4 others within four point spacings); the fit and the deviation map "
            "keep them",
            stray_points=n_all - n,
        )
    if start.given is not None:
        search = search.with_note(
            "as_given",
            "the scan already lay on the CAD surface as given (in the CAD's frame): the global "
            "alignment was skipped; the fit, the doubt rule and the twin-pose search ran as always",
        )
    if others and not search.ambiguous:
        search = search.with_note(
            "alignment_undecided",
            "the global alignment could not tell two poses apart on points sampled from the CAD "
            f"({start.alignment.reason}); the fit against the CAD's own surface told them apart",
        )
    return search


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
    search: PoseSearch,
    *,
    gate,
    config,
    seed,
    say,
    air=0.0,
    rounds=4,
) -> tuple[Transform, SurfaceFit, PoseSearch]:
    """More rounds of nudges and face half-turns from the pose the search kept, while that one is still doubtful
    and each round finds a better one (a nudge can land in the next local minimum, a step short of the truth; a
    wider search's pose can be a twin of it; a scan of a plate with a row of holes can sit a few steps off), up to
    ``rounds``; the rounds' words joined."""
    for _ in range(rounds):
        doubt = _doubt(fit, A, air)
        if not doubt:
            break
        say("fit", 0.68, f"{doubt}: searching again around the best pose so far")
        others = _nudges(T, surface, gate) + _face_turns(T, surface)
        T2, fit2, later = resolve_symmetry(P, surface, T, fit, gate=gate, config=config, seed=seed, others=others)
        if later.ambiguous or later.finding is None:
            break  # nothing better (or no telling): the search's pose and words so far
        T, fit, search = T2, fit2, then(search, later)
    return T, fit, search


AIR_MOST = 0.10  # the largest share of strays the doubt rule discounts: beyond it the "strays" are the scan itself


def _isolated(A: NDArray) -> NDArray[np.bool_]:
    """The scan's points scattered in the air: :func:`preprocess.isolated_points` at four times its spacing."""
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
    cfg = replace(config.align, hypotheses=2 * config.align.hypotheses, agreeing_hypotheses=2 * config.align.hypotheses)
    src = prepare(A, config=cfg, name="scan")
    tgt = prepare(cad, config=cfg, name="CAD", spacing_hint=mesh_spacing(src, cfg))
    poses = global_poses(src, tgt, config=cfg, seed=seed + 1)
    return tuple(Start(f"a wider global search's pose {k + 1}", T) for k, T in enumerate(poses))


def _nudges(T: Transform, surface: Surface, gate: float) -> tuple:
    """The fitted pose moved by a ninth and a third of the gate along and against each principal axis of the
    CAD: starts for a fit that settled in a local minimum next to the truth (closest points on the wrong one of
    two parallel faces hold it there even with a wide kernel: a one-sided scan of a stepped part sat 1.9 mm
    off, 10 % of its points off the surface)."""
    V = surface.mesh.vertices
    _, _, axes = np.linalg.svd(V - V.mean(0), full_matrices=False)
    return tuple(
        Start(
            f"the fitted pose moved {sign * k:+.3g} along principal axis {i + 1}",
            make_transform(None, sign * k * a) @ T,
        )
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
        Start(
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
    return (Start("global alignment's runner-up", alignment.runner_up),)
