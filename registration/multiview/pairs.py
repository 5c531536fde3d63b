"""Which pairs of scans to register, and the book of pairwise registrations.

FPFH similarity orders the work (it decides nothing); every scan is registered against its most
similar partners first, then against more only while the scans are not yet connected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.config import AlignConfig
from scanqc.registration.multiview.tree import Components, Key, components
from scanqc.registration.pairwise.pipeline import PreparedCloud, align_prepared
from scanqc.registration.pairwise.result import RegistrationResult
from scanqc.registration.transforms import Transform, invert, pose_error, translation


def similarity(features: list[NDArray], *, sample: int = 800, seed: int = 0) -> NDArray[np.float64]:
    """Share of mutual nearest neighbours in FPFH space between every two scans (on a seeded
    subset of each scan's features, brute force): cheap, and overlapping pairs rank first."""
    rng = np.random.default_rng(seed)
    subs, sq = [], []
    for F in features:
        F = np.asarray(F, dtype=np.float64)
        if len(F) > sample:
            F = F[np.sort(rng.choice(len(F), size=sample, replace=False))]
        subs.append(F)
        sq.append(np.einsum("ij,ij->i", F, F))
    n = len(features)
    S = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            D = sq[i][:, None] + sq[j][None, :] - 2.0 * subs[i] @ subs[j].T
            ij, ji = np.argmin(D, axis=1), np.argmin(D, axis=0)
            mutual = int(np.sum(ji[ij] == np.arange(len(ij))))
            S[i, j] = S[j, i] = mutual / max(1, min(len(ij), len(ji)))
    return S


@dataclass(frozen=True)
class Candidates:
    """The similarity matrix, each scan's partners most similar first, and the first pairs to
    register (each scan's ``per_scan`` most similar, most similar pair first)."""

    similarity: NDArray[np.float64]
    ranked: tuple[tuple[int, ...], ...]
    first: tuple[Key, ...]


def candidate_pairs(S: NDArray, per_scan: int) -> Candidates:
    n = len(S)
    ranked = tuple(tuple(int(j) for j in np.argsort(-S[i], kind="stable") if j != i) for i in range(n))
    first = sorted({(min(i, j), max(i, j)) for i in range(n) for j in ranked[i][:per_scan]}, key=lambda e: -S[e])
    return Candidates(similarity=S, ranked=ranked, first=tuple(first))


def to_local(T_file: Transform, src: PreparedCloud, tgt: PreparedCloud) -> Transform:
    return translation(-tgt.origin) @ T_file @ translation(src.origin)


def to_file(T_local: Transform, src: PreparedCloud, tgt: PreparedCloud) -> Transform:
    return translation(tgt.origin) @ T_local @ translation(-src.origin)


@dataclass(eq=False)
class PairBook:
    """The working set of pairwise registrations while the graph is built (mutable, and only
    while it is built: :meth:`freeze` hands the stages after it a :class:`Pairwise`).

    results : trusted or not, every global registration run (key: scan indices, smaller first)
    local : each pair's measured relative pose in the scans' local frames (refined once confirmed)
    rejected : pairs ruled out for good (cycles, the fine check), with the reason
    guesses : (file, stored pose to that file's frame) of a scan from a multi-scan file (E57, PTX), by
        index: two scans of one file are registered from their relative stored pose first, and from
        scratch when that pose does not hold
    stored : per pair started from stored poses, how that pose fared (:meth:`_verdict`)
    """

    prepared: list[PreparedCloud]
    config: AlignConfig
    seed: int
    results: dict = field(default_factory=dict)
    local: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    confirmed: set = field(default_factory=set)
    attempts: list = field(default_factory=list)
    guesses: dict = field(default_factory=dict)
    stored: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.attempts = [0] * len(self.prepared)

    def register(self, i: int, j: int, say=None) -> None:
        key = (min(i, j), max(i, j))
        if key in self.results:
            return
        s, t = key
        ps, pt = self.prepared[s], self.prepared[t]
        if say is not None:
            say(f"global registration {ps.name} -> {pt.name}")
        r = None
        (fs, Gs), (ft, Gt) = self.guesses.get(s, (None, None)), self.guesses.get(t, (None, None))
        if fs is not None and fs == ft:  # checked, not trusted: the trust rule judges it as any other pose
            T0 = invert(Gt) @ Gs
            r = align_prepared(ps, pt, config=self.config, T_init=T0)
            self.stored[key] = self._verdict(r, T0)
        if r is None or not r.ok:
            r = align_prepared(ps, pt, config=self.config, seed=self.seed + 31 * s + t)
        self.results[key] = r
        self.local[key] = to_local(r.T_target_source, ps, pt)
        self.attempts[s] += 1
        self.attempts[t] += 1

    @staticmethod
    def _verdict(r: RegistrationResult, T0: Transform) -> tuple[str, float, float]:
        """("held" | "corrected" | "replaced", rotation deg, translation) of the stored relative pose
        against the registration that started from it (corrected: off by over 1 deg or 2 voxels)."""
        if not r.ok:
            return "replaced", float("nan"), float("nan")
        rot, tr = pose_error(r.T_target_source, T0)
        return ("corrected" if rot > 1.0 or tr > 2 * r.voxel_size else "held"), rot, tr

    def usable(self) -> set[Key]:
        return {k for k, r in self.results.items() if r.ok and k not in self.rejected}

    def components(self) -> Components:
        return components(len(self.prepared), self.usable())

    def weight(self, k: Key) -> float:
        return min(self.results[k].fitness, self.results[k].overlap)

    def connect(self, ranked, max_attempts: int, say=None) -> None:
        """More global registrations between components, most similar pairs first, while some scan
        with attempts left has an untried partner in another component."""
        n = len(self.prepared)
        cc = self.components()
        progress = True
        while progress and cc.count() > 1:
            progress = False
            for i in range(n):
                if self.attempts[i] >= max_attempts:
                    continue
                j = next(
                    (j for j in ranked[i] if (min(i, j), max(i, j)) not in self.results and cc.find(i) != cc.find(j)),
                    None,
                )
                if j is not None:
                    self.register(i, j, say)
                    cc = self.components()
                    progress = True

    def freeze(self, tree: list[Key]) -> Pairwise:
        return Pairwise(
            results=dict(self.results), local=dict(self.local), rejected=dict(self.rejected), tree=tuple(tree)
        )


@dataclass(frozen=True, eq=False)
class Pairwise:
    """The pair stage's outcome: every registration, the local relative poses, the rejections with
    their reasons and the consistent spanning tree whose edges were confirmed at the finest level."""

    results: dict[Key, RegistrationResult]
    local: dict[Key, Transform]
    rejected: dict[Key, str]
    tree: tuple[Key, ...]

    def usable(self) -> set[Key]:
        return {k for k, r in self.results.items() if r.ok and k not in self.rejected}
