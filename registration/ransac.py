"""RANSAC on FPFH matches, drawn and scored in batches (numpy).

    features -> mutual nearest matches -> hypotheses from 3 matches -> checks -> inliers among the matches
    -> the best few poses judged on the whole cloud

The hypothesis test is Open3D's (``registration_ransac_based_on_feature_matching`` with its edge-length
checker at 0.9 and its distance checker): three distinct matches, every edge of the source triangle
within 0.9 of the target's, a point-to-point fit (Umeyama, no scale), all three within ``distance``
after it. Two things differ, and they are what make it several times faster (bench/align.py):

- a hypothesis is counted on the *matches* (how many land within ``distance``), the classic RANSAC
  score, instead of a nearest-neighbour search of the whole cloud for every hypothesis that passes the
  checks (Open3D 0.20 does that search; on a noisy bunny pair it is 50 of its 67 ms);
- the whole cloud still decides in the end: the best ``finalists`` distinct poses by that count are each
  judged on the cloud (fitness, then RMSE, as Open3D compares), so a pose that many wrong matches happen
  to agree on does not win over the one the surfaces agree on.

Hypotheses are drawn ``batch`` at a time, and drawing stops once ``k >= log(1 - confidence) / log(1 - w^3)``
draws, ``w`` the best pose's inlier share among the matches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .neighbors import nearest
from .transforms import Transform

EDGE_SIMILARITY = 0.9  # Open3D's CorrespondenceCheckerBasedOnEdgeLength, as its tutorial sets it
MIN_MUTUAL = 9  # fewer mutual matches than this: every source point's nearest match serves (as in Open3D)
FINALISTS = 8


@dataclass(frozen=True)
class RansacResult:
    """The chosen pose and how it was found. ``fitness``: share of the source points within ``distance`` of the
    target under it; ``inlier_matches``: matches within ``distance``; ``matches``: matches drawn from."""

    T_target_source: Transform
    fitness: float
    inlier_rmse: float
    inlier_matches: int
    matches: int
    iterations: int


def mutual_matches(F_src: NDArray, F_tgt: NDArray) -> NDArray[np.intp]:
    """(M, 2) rows (source index, target index) of mutual nearest neighbours in feature space (Euclidean,
    the exact minimum; ties go to the lower index); when fewer than MIN_MUTUAL are mutual, every source
    point with its nearest target point."""
    A = np.asarray(F_src, dtype=np.float64)
    B = np.asarray(F_tgt, dtype=np.float64)
    if len(A) == 0 or len(B) == 0:
        return np.empty((0, 2), dtype=np.intp)
    nb, na = np.einsum("ij,ij->i", B, B), np.einsum("ij,ij->i", A, A)
    j = np.empty(len(A), dtype=np.intp)  # each source row's nearest target row
    i, best = np.zeros(len(B), dtype=np.intp), np.full(len(B), np.inf)  # each target row's nearest source row
    for k in range(0, len(A), 128):  # blocks of rows: the (128, N) products stay in cache (2x faster than one product)
        G = A[k:k + 128] @ B.T
        G *= -2.0  # squared distances less a per-row (or per-column) constant: the argmin is the same
        j[k:k + 128] = np.argmin(G + nb[None, :], axis=1)
        D = G + na[k:k + 128, None]
        rows = np.argmin(D, axis=0)
        d = D[rows, np.arange(len(B))]
        closer = d < best  # strictly: an earlier block keeps a tie
        best[closer], i[closer] = d[closer], rows[closer] + k
    src = np.arange(len(A))
    mutual = np.flatnonzero(i[j] == src)
    keep = mutual if len(mutual) >= MIN_MUTUAL else src
    return np.stack([keep, j[keep]], axis=1)


def ransac(src_points: NDArray, tgt_points: NDArray, matches: NDArray, *, distance: float, seed: int,
           max_iterations: int, confidence: float, tgt_tree=None, batch: int = 1024,
           finalists: int = FINALISTS) -> RansacResult:
    """The best pose of source onto target from ``matches`` ((M, 2) source, target indices); ``tgt_tree`` (a
    registration.neighbors Tree over ``tgt_points``) judges the finalists. Identity with fitness 0 when no
    hypothesis passes the checks (fewer than 3 matches, or none consistent)."""
    S = np.asarray(src_points, dtype=np.float64)
    P, Q = S[matches[:, 0]], np.asarray(tgt_points, dtype=np.float64)[matches[:, 1]]
    M = len(matches)
    rng = np.random.default_rng(int(seed) % (2**63))
    c = P.mean(axis=0) if M else np.zeros(3)
    pool = _Pool(finalists, c, float(np.max(np.linalg.norm(P - c, axis=1))) if M else 0.0, distance)
    done, needed = 0, max_iterations
    while M >= 3 and done < min(needed, max_iterations):
        n = min(batch, max_iterations - done)
        done += n
        R, t, counts, sq = _hypotheses(P, Q, rng.integers(0, M, size=(n, 3)), distance)
        for h in np.lexsort((sq, -counts))[:finalists]:  # this batch's best, most inliers first
            pool.offer(R[h], t[h], int(counts[h]), float(sq[h]))
        if pool.best_count:
            needed = _draws_needed(pool.best_count / M, confidence)
    if not pool.entries:
        return RansacResult(np.eye(4), 0.0, 0.0, 0, M, done)
    from .neighbors import Tree

    tree = tgt_tree if tgt_tree is not None else Tree(np.asarray(tgt_points, dtype=np.float64))
    judged = [(_on_cloud(S, tree, T, distance), count, T) for T, count, _ in pool.entries]
    (fit, neg_rmse), count, T = max(judged, key=lambda j: (j[0], j[1]))
    return RansacResult(T, fit, -neg_rmse, count, M, done)


def _draws_needed(w: float, confidence: float) -> float:
    if w >= 1.0:
        return 0.0
    p = w ** 3
    if p <= 0.0:
        return math.inf
    return math.log(1.0 - min(confidence, 1.0 - 1e-12)) / math.log1p(-p)


def _hypotheses(P: NDArray, Q: NDArray, idx: NDArray, distance: float):
    """The draws of ``idx`` (n, 3) that pass the checks: rotations (h, 3, 3), translations (h, 3), inlier
    matches (h,) and the sum of their squared residuals (h,)."""
    a, b, c = idx.T
    ok = (a != b) & (b != c) & (a != c)
    for u, v in ((a, b), (b, c), (a, c)):
        ds = np.linalg.norm(P[u] - P[v], axis=1)
        dt = np.linalg.norm(Q[u] - Q[v], axis=1)
        ok &= (ds >= EDGE_SIMILARITY * dt) & (dt >= EDGE_SIMILARITY * ds)
    idx = idx[ok]
    R, t = _umeyama(P[idx], Q[idx])
    moved = np.einsum("hij,hkj->hki", R, P[idx]) + t[:, None, :]
    ok = np.all(np.sum((moved - Q[idx]) ** 2, axis=2) <= distance * distance, axis=1)
    R, t = R[ok], t[ok]
    counts, sq = np.zeros(len(R), dtype=np.int64), np.zeros(len(R))
    step = max(1, 2_000_000 // max(len(P), 1))  # every match under every hypothesis, (h, M), in blocks of rows
    for k in range(0, len(R), step):
        r2 = np.sum((np.einsum("hij,mj->hmi", R[k:k + step], P) + t[k:k + step, None, :] - Q[None]) ** 2, axis=2)
        inl = r2 <= distance * distance
        counts[k:k + step], sq[k:k + step] = inl.sum(axis=1), np.where(inl, r2, 0.0).sum(axis=1)
    return R, t, counts, sq


def _umeyama(A: NDArray, B: NDArray) -> tuple[NDArray, NDArray]:
    """Least-squares rotations and translations (no scale) taking each (3, 3) point set of A onto B's."""
    ca, cb = A.mean(axis=1), B.mean(axis=1)
    H = np.einsum("hki,hkj->hij", A - ca[:, None], B - cb[:, None])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = Vt.transpose(0, 2, 1), U.transpose(0, 2, 1)
    D = np.ones((len(A), 3))
    D[:, 2] = np.where(np.linalg.det(V @ Ut) < 0, -1.0, 1.0)  # a proper rotation, never a reflection
    R = (V * D[:, None, :]) @ Ut  # V diag(1, 1, d) U^T
    return R, cb - np.einsum("hij,hj->hi", R, ca)


class _Pool:
    """The ``size`` best distinct poses by inlier matches (then lower squared residuals). Two poses are one when
    they move every match's source point (within ``radius`` of ``center``) by less than ``distance`` relative to
    each other; the better of the two is kept."""

    def __init__(self, size: int, center: NDArray, radius: float, distance: float) -> None:
        self.size, self.center, self.radius, self.distance = size, center, radius, distance
        self.entries: list[tuple[Transform, int, float]] = []

    @property
    def best_count(self) -> int:
        return self.entries[0][1] if self.entries else 0

    def offer(self, R: NDArray, t: NDArray, count: int, sq: float) -> None:
        key = (-count, sq)
        if len(self.entries) == self.size and key >= (-self.entries[-1][1], self.entries[-1][2]):
            return
        for k, (T, c, s) in enumerate(self.entries):
            if self._same(T, R, t):
                if key < (-c, s):
                    self.entries[k] = (_matrix(R, t), count, sq)
                    self.entries.sort(key=lambda e: (-e[1], e[2]))
                return
        self.entries.append((_matrix(R, t), count, sq))
        self.entries.sort(key=lambda e: (-e[1], e[2]))
        del self.entries[self.size:]

    def _same(self, T: Transform, R: NDArray, t: NDArray) -> bool:
        cos = np.clip((np.trace(T[:3, :3].T @ R) - 1.0) / 2.0, -1.0, 1.0)
        shift = np.linalg.norm(T[:3, :3] @ self.center + T[:3, 3] - (R @ self.center + t))
        return bool(np.arccos(cos) * self.radius + shift < self.distance)


def _matrix(R: NDArray, t: NDArray) -> Transform:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _on_cloud(S: NDArray, tree, T: Transform, distance: float) -> tuple[float, float]:
    """(fitness, -inlier RMSE) of the source under T against the target tree: Open3D's order of merit."""
    d, _ = nearest(tree, S @ T[:3, :3].T + T[:3, 3], distance)
    ok = np.isfinite(d)
    if not ok.any():
        return 0.0, 0.0
    return float(ok.mean()), -float(np.sqrt(np.mean(d[ok] ** 2)))
