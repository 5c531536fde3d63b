"""The search of a part's symmetric twins and other candidate poses, as data: which starts were refitted, what
each scored, the pose kept, and what the search found to say (:class:`PoseSearch`, coded notes).

Machined parts are often nearly symmetric (a plate with holes looks the same turned over), and a fit can
settle in the twin pose, where only the asymmetric features disagree. :func:`resolve_symmetry` refits the
half-turns about the CAD's principal axes (and other starts: the global alignment's runner-up, a wider
search's poses, nudges and face half-turns), keeps the pose the robust score prefers, and refuses when two
different poses cannot be told apart."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import Problem
from scanqc.registration.icp import kernel_weights
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.inspection.fit import SurfaceFit, fit_to_surface, surface_pairs
from scanqc.registration.transforms import Transform, apply, make_transform, pose_error

if TYPE_CHECKING:
    from scanqc.registration.inspection.config import InspectConfig

DOUBT_RATIO = 0.95  # a pose left doubtful by every search, with a different one within 5 % of its score: ambiguous


@dataclass(frozen=True, eq=False)
class Start:
    """A pose to refit from: ``kind`` "fitted" (the first fit), "turn" (a half-turn about principal axis
    ``axis`` of the pose it was made from; ``twin``: of the first fit, or of one of its twins) or "other"."""

    label: str
    T: Transform
    kind: Literal["fitted", "turn", "other"] = "other"
    axis: int | None = None
    twin: bool = False


@dataclass(frozen=True)
class Candidate:
    """A start's pose after its refit, and its robust score (mean Tukey weight at the first fit's scale)."""

    pose: str
    score: float

    def to_dict(self) -> dict:
        return {"pose": self.pose, "score": self.score}


@dataclass(frozen=True)
class PoseSearch:
    """What the pose search tried and found. ``finding``: the search's word on the pose it kept (a better
    pose kept, or ambiguous: then the inspection is refused); ``still_doubtful``: a doubt no search removed;
    ``notes``: how the pose was reached (strays set aside, the scan as given, an undecided alignment)."""

    candidates: tuple[Candidate, ...] = ()
    score: float | None = None
    runner_up: Candidate | None = None
    ambiguous: bool = False
    finding: Problem | None = None
    still_doubtful: Problem | None = None
    notes: tuple[Problem, ...] = ()

    def problems(self) -> tuple[Problem, ...]:
        return tuple(p for p in (self.finding, self.still_doubtful, *self.notes) if p is not None)

    def has(self, code: str) -> bool:
        return any(p.code == code for p in self.problems())

    def note(self, code: str) -> Problem | None:
        return next((p for p in self.problems() if p.code == code), None)

    def with_note(self, code: str, message: str, **details) -> PoseSearch:
        return replace(self, notes=(*self.notes, Problem(code, message, details)))

    def to_dict(self) -> dict:
        """The JSON ``symmetry`` object: the candidates, the scores, and each finding's message under its key."""
        out: dict = {"candidates": [c.to_dict() for c in self.candidates]}
        if self.score is not None:
            out["score"] = self.score
        if self.runner_up is not None:
            out["runner_up"] = self.runner_up.to_dict()
        if self.ambiguous:
            out["ambiguous"] = True
        if self.finding is not None:
            out["message"] = self.finding.message
        if self.still_doubtful is not None:
            out["still_doubtful"] = self.still_doubtful.message
        for p in self.notes:
            out[_NOTE_KEYS[p.code]] = p.message
        out["codes"] = [p.code for p in self.problems()]
        return out


_NOTE_KEYS = {
    "strays_set_aside": "alignment_without_strays",
    "as_given": "as_given",
    "alignment_undecided": "alignment_undecided",
}


def robust_score(P: NDArray, surface: Surface, T: Transform, scale: float, gate: float) -> float:
    """Mean Tukey weight (fixed scale) of the plane residuals: comparable across candidate poses."""
    pairs, n = surface_pairs(surface, apply(T, P), gate)
    return float(kernel_weights(pairs.residuals("point_to_plane"), "tukey", scale).sum() / max(n, 1))


@dataclass
class _Refits:
    """The refits of one search: a short fit on a small probe first; only starts that come close to the best
    so far are refined on the larger subset (a wrong turn usually scores far lower at once)."""

    probe: NDArray
    sub: NDArray
    surface: Surface
    scale: float
    gate: float
    seed: int
    best_probe: float = 0.0

    def score(self, T: Transform, on_probe: bool = False) -> float:
        return robust_score(self.probe if on_probe else self.sub, self.surface, T, self.scale, self.gate)

    def refit(self, T_start: Transform) -> tuple[Transform, SurfaceFit, float]:
        s, g = self.surface, self.gate
        Tq, fq = fit_to_surface(
            self.probe, s, T_start, gate=g, iterations=10, max_points=3000, seed=self.seed, anneal=g / 3
        )
        if self.score(Tq, on_probe=True) >= 0.8 * self.best_probe:
            Tq, fq = fit_to_surface(self.sub, s, Tq, gate=g, iterations=40, max_points=10000, seed=self.seed)
        self.best_probe = max(self.best_probe, self.score(Tq, on_probe=True))
        return Tq, fq, self.score(Tq)


def _principal_flips(surface: Surface, seed: int) -> list[Transform]:
    """Half-turns about the principal axes of points sampled on the CAD, through their centroid."""
    mesh = surface.mesh
    C = mesh.sample_points(float(np.sqrt(mesh.area / 20000)), seed=seed, max_points=20000).points
    c = C.mean(0)
    _, _, axes = np.linalg.svd(C - c, full_matrices=False)
    return [
        make_transform(None, c) @ make_transform(2 * np.outer(a, a) - np.eye(3)) @ make_transform(None, -c)
        for a in axes
    ]


def _turns(flips: list[Transform], frontier: tuple) -> list[Start]:
    """The principal half-turns of the frontier's pose, except the one that made it (that turn again: back
    where it came from)."""
    start, T = frontier[0], frontier[1]
    fitted = start.kind == "fitted"
    return [
        Start(
            f"half-turn about principal axis {k + 1}"
            if fitted
            else f"{start.label} + half-turn about principal axis {k + 1}",
            Fk @ T,
            kind="turn",
            axis=k,
            twin=fitted or start.twin,
        )
        for k, Fk in enumerate(flips)
        if not (start.kind == "turn" and start.axis == k)
    ]


def _search(P, surface: Surface, T: Transform, fit: SurfaceFit, gate: float, seed: int, others: tuple) -> list[tuple]:
    """Every refitted start, best first: (start, pose, fit, score). The half-turns are searched from the best
    pose so far, and again from any better one (a first fit that is only near a twin lands, after one turn,
    near another twin rather than on the truth)."""
    rng = np.random.default_rng(seed)
    sub = P if len(P) <= 10000 else P[rng.choice(len(P), 10000, replace=False)]
    probe = sub if len(sub) <= 3000 else sub[rng.choice(len(sub), 3000, replace=False)]
    refits = _Refits(probe, sub, surface, max(fit.kernel_scale, 1e-12), gate, seed)
    refits.best_probe = refits.score(T, on_probe=True)
    frontier = (Start("as fitted", T, kind="fitted"), T, fit, refits.score(T))
    cands, flips = [frontier], _principal_flips(surface, seed)
    for round_ in range(3):
        found = []
        for start in _turns(flips, frontier) + (list(others) if round_ == 0 else []):
            found.append((start, *refits.refit(start.T)))
        cands = sorted(cands + found, key=lambda x: -x[3])
        if cands[0] is frontier or all(x[3] <= frontier[3] + 1e-12 for x in found):
            break
        frontier = cands[0]
    return cands


def resolve_symmetry(
    P: NDArray,
    surface: Surface,
    T: Transform,
    fit: SurfaceFit,
    *,
    gate: float,
    config: InspectConfig,
    seed: int = 0,
    others: tuple[Start, ...] = (),
) -> tuple[Transform, SurfaceFit, PoseSearch]:
    """The pose the robust score prefers among the first fit, its principal half-turns and the ``others``,
    fully refined; ambiguous when a different pose scores within ``config.symmetry_ratio`` of it."""
    cands = _search(P, surface, T, fit, gate, seed, others)
    start, Tb, fb, sb = cands[0]
    first = next(c[3] for c in cands if c[0].kind == "fitted")
    ext = float(np.linalg.norm(np.ptp(surface.mesh.vertices, axis=0)))
    finding = None
    if start.kind != "fitted":  # another pose fits better: refine it fully
        Tb, fb = fit_to_surface(
            P, surface, Tb, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed
        )
        rot, trans = pose_error(Tb, T)
        if rot > 0.05 or trans > 1e-3 * ext:  # (else the same pose, refined a little further: nothing to say)
            finding = _kept(start, sb, first)
    search = PoseSearch(candidates=tuple(Candidate(c[0].label, c[3]) for c in cands), score=sb, finding=finding)
    for other, T2, _, s2 in cands[1:]:
        rot, trans = pose_error(T2, Tb)
        if rot > 1.0 or trans > 0.01 * ext:  # the best-scoring pose that differs from the chosen one
            search = replace(search, runner_up=Candidate(other.label, s2))
            if s2 >= config.symmetry_ratio * sb:
                search = replace(search, ambiguous=True, finding=_symmetric(other.label, s2, sb))
            break
    return Tb, fb, search


def _kept(start: Start, score: float, first: float) -> Problem:
    rest = f"{start.label} fits better (score {score:.3f} against {first:.3f}) and was kept"
    if start.twin:
        return Problem("twin_pose_kept", f"the first fit had settled in a symmetric twin pose; {rest}", {"rest": rest})
    return Problem("better_pose_kept", f"the first fit was not the best pose; {rest}", {"rest": rest})


def _symmetric(other: str, s2: float, sb: float) -> Problem:
    return Problem(
        "symmetric_part",
        f"ambiguous: the part is (nearly) symmetric and another pose ({other}) fits as well as the chosen one "
        f"({s2:.4f} vs {sb:.4f}); give the part's orientation (an initial transform)",
        {"other": other, "score": sb, "other_score": s2},
    )


def then(earlier: PoseSearch, later: PoseSearch) -> PoseSearch:
    """A later round's search after an earlier one's: its pose and scores, every candidate, the words joined."""
    late = later.finding
    words = late.details["rest"] if late is not None and late.code == "better_pose_kept" else late and late.message
    joined = "; then ".join(m for m in (earlier.finding and earlier.finding.message, words) if m)
    first = earlier.finding or late
    finding = None if first is None else Problem(first.code, joined, first.details)
    return replace(later, candidates=earlier.candidates + later.candidates, finding=finding)


def doubtful(search: PoseSearch, still: str) -> PoseSearch:
    """The searches' last word on a pose they left doubtful: ambiguous when a different pose scores within
    ``DOUBT_RATIO`` of it (on a nearly symmetric part a search that never reached the truth walks between
    such poses: picking one would report a wrong map as the part's), else kept, with the doubt said."""
    best, other = search.score, search.runner_up
    if best and other and other.score >= DOUBT_RATIO * best:
        return replace(
            search,
            ambiguous=True,
            finding=Problem(
                "no_good_pose",
                f"ambiguous: no pose found fits the part well (the best still has {still}) and another pose "
                f"({other.pose}) fits nearly as well ({other.score:.4f} vs {best:.4f}); give the part's "
                "orientation (an initial transform)",
                {"other": other.pose, "score": best, "other_score": other.score},
            ),
        )
    return replace(
        search,
        still_doubtful=Problem(
            "still_doubtful",
            f"the best pose found still has {still}: a defect that large, the wrong part, "
            "or a pose no search found (check the map, or give the pose with --init)",
        ),
    )
