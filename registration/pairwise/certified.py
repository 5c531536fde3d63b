"""A certifiable global registration in the TEASER++ line (Yang, Shi, Carlone, T-RO 2020).

    FPFH matches -> pairwise-consistency graph -> maximum clique -> GNC-TLS pose -> certificate

- **Consistency**: matches i and j are consistent when their two lengths agree,
  ``| |s_i - s_j| - |t_i - t_j| | <= 2 eps`` (a rigid motion keeps lengths; ``eps`` bounds the noise).
  Inliers are pairwise consistent, so they lie in a clique of that graph. The clique is grown
  greedily from the most connected matches, after pruning every match whose degree cannot reach
  the best clique so far (a heuristic maximum clique, as TEASER++ offers).
- **Pose**: truncated least squares over the clique (residuals ``|t_i - R s_i - t|`` truncated at
  ``eps``), solved by graduated non-convexity (Yang et al., RA-L 2020) with weighted Horn steps.
- **Certificate**: a branch and bound over rotations (angle-axis cubes, Hartley and Kahl 2009) on
  translation-invariant measurements (differences of random pairs of *all* matches) proves an
  upper bound on how many of them any rotation can explain within ``2 eps``. The pose is certified
  when its rotation explains at least that bound less ``slack``: no rotation does better. When the
  search cannot close the gap within its budget, or the bound is not met, the result says so and
  the caller refuses the pose.
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.transforms import Transform

MAX_MATCHES = 1500
TIMS = 500


@dataclass(frozen=True)
class Certificate:
    certified: bool
    explained: int  # measurements the pose's rotation explains
    bound: int  # no rotation explains more (proven), or the open bound when the search stopped
    measurements: int
    nodes: int
    closed: bool  # the search finished (the bound is the optimum's)
    clique: int
    matches: int
    reason: str

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def matches(F_src: NDArray, F_tgt: NDArray) -> NDArray[np.int64]:
    """Mutual nearest neighbours in feature space (at most MAX_MATCHES, most distinctive first)."""
    from scipy.spatial import cKDTree

    d1, j = cKDTree(F_tgt).query(F_src, k=2)
    _, i = cKDTree(F_src).query(F_tgt, k=1)
    s = np.flatnonzero(i[j[:, 0]] == np.arange(len(F_src)))
    ratio = d1[s, 0] / np.maximum(d1[s, 1], 1e-300)
    s = s[np.argsort(ratio, kind="stable")[:MAX_MATCHES]]
    return np.column_stack([s, j[s, 0]])


def consistency(S: NDArray, T: NDArray, eps: float) -> NDArray[np.bool_]:
    ds = np.linalg.norm(S[:, None] - S[None], axis=2)
    dt = np.linalg.norm(T[:, None] - T[None], axis=2)
    A = np.abs(ds - dt) <= 2 * eps
    np.fill_diagonal(A, False)
    return A


def max_clique(A: NDArray[np.bool_], *, seeds: int = 12) -> NDArray[np.int64]:
    """A large clique of the graph ``A``: greedy growth from the ``seeds`` most connected nodes,
    each time taking the candidate with most neighbours among the remaining candidates."""
    deg = A.sum(1)
    Af = A.astype(np.float32)
    best = np.zeros(0, np.int64)
    for v in np.argsort(-deg, kind="stable")[:seeds]:
        if deg[v] + 1 <= len(best):
            break  # no clique through v (or any later seed) can be larger
        clique, cand = [int(v)], np.flatnonzero(A[v] & (deg + 1 > len(best)))
        mask = np.zeros(len(A), np.float32)
        while len(cand):
            mask[:] = 0
            mask[cand] = 1
            k = int(cand[int(np.argmax(Af[cand] @ mask))])
            clique.append(k)
            cand = cand[A[k, cand]]
        if len(clique) > len(best):
            best = np.array(clique, np.int64)
    return best


def horn(S: NDArray, T: NDArray, w: NDArray) -> Transform:
    sw = w.sum()
    cs, ct = w @ S / sw, w @ T / sw
    U, _, Vt = np.linalg.svd(((S - cs) * w[:, None]).T @ (T - ct))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, ct - R @ cs
    return X


def gnc_tls(S: NDArray, T: NDArray, eps: float, *, iterations: int = 100) -> tuple[Transform, NDArray]:
    """Truncated least squares by graduated non-convexity: (pose, inlier mask)."""
    w = np.ones(len(S))
    X = horn(S, T, w)
    r2 = np.sum((T - S @ X[:3, :3].T - X[:3, 3]) ** 2, axis=1)
    c2 = eps * eps
    mu = max(1.0 / (2 * r2.max() / c2 - 1), 1e-6) if r2.max() > c2 else 1e6
    for _ in range(iterations):
        lo, hi = mu / (mu + 1) * c2, (mu + 1) / mu * c2
        w = np.where(r2 <= lo, 1.0, np.where(r2 >= hi, 0.0, np.sqrt(c2 * mu * (mu + 1) / np.maximum(r2, 1e-300)) - mu))
        if w.sum() < 3:
            break
        X = horn(S, T, w)
        r2 = np.sum((T - S @ X[:3, :3].T - X[:3, 3]) ** 2, axis=1)
        if mu > 1e4:
            break
        mu *= 1.4
    return X, r2 <= c2


def _rots(V: NDArray) -> NDArray:
    """Rotation matrices of angle-axis vectors (K, 3), Rodrigues' formula, vectorised."""
    a = np.linalg.norm(V, axis=1)
    k = V / np.maximum(a, 1e-300)[:, None]
    K = np.zeros((len(V), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return np.eye(3) + np.sin(a)[:, None, None] * K + (1 - np.cos(a))[:, None, None] * (K @ K)


_CORNERS = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3).astype(np.float64)


def _angles(R: NDArray, R0: NDArray) -> NDArray:
    c = (np.einsum("kij,ij->k", R, R0) - 1.0) / 2.0  # trace(R0^T R)
    return np.arccos(np.clip(c, -1.0, 1.0))


def rotation_bound(
    a: NDArray,
    b: NDArray,
    tol: float,
    *,
    away_from: NDArray,
    delta: float,
    max_nodes: int = 60_000,
    seconds: float = 6.0,
    incumbent: int = 0,
) -> tuple[int, int, bool, NDArray, int]:
    """Branch and bound on SO(3) over the rotations farther than ``delta`` (rad) from ``away_from``:
    (best count found, proven upper bound, closed, best rotation, nodes) for
    ``max_R #{k: |R a_k - b_k| <= tol}``. A cube of half side h about the angle-axis c holds
    rotations within sqrt(3) h of R(c) (Hartley and Kahl), which move a_k by at most
    2 sin(sqrt(3) h / 2) |a_k|: the upper bound counts the k within tol plus that. Cubes wholly
    within ``delta`` of ``away_from`` are dropped; a centre within it gives no count."""
    na = np.linalg.norm(a, axis=1)
    best, best_R = incumbent, np.eye(3)
    order = itertools.count(1)  # a unique tie-break: the heap never compares the arrays
    heap, nodes, t0 = [(-len(a), 0, np.zeros(3), np.pi)], 0, time.perf_counter()
    while heap:
        neg_up, _, c, h = heapq.heappop(heap)
        if -neg_up <= best:
            return best, best, True, best_R, nodes
        if nodes >= max_nodes or time.perf_counter() - t0 > seconds:
            return best, -neg_up, False, best_R, nodes
        hh = h / 2
        C = c + _CORNERS * hh
        C = C[np.linalg.norm(C, axis=1) - np.sqrt(3) * hh <= np.pi]  # inside the ball of rotations
        if not len(C):
            continue
        R = _rots(C)
        ang = _angles(R, away_from)
        far = ang + np.sqrt(3) * hh > delta  # holds rotations far from the pose
        C, R, ang = C[far], R[far], ang[far]
        if not len(C):
            continue
        e = np.linalg.norm(np.einsum("kij,mj->kmi", R, a) - b[None], axis=2)
        lo = np.where(ang > delta, np.count_nonzero(e <= tol, axis=1), 0)
        up = np.count_nonzero(e <= tol + 2 * np.sin(min(np.sqrt(3) * hh, np.pi) / 2) * na[None], axis=1)
        nodes += len(C)
        k = int(np.argmax(lo))
        if lo[k] > best:
            best, best_R = int(lo[k]), R[k]
        for q in np.flatnonzero(up > best):
            heapq.heappush(heap, (-int(up[q]), next(order), C[q], hh))
    return best, best, True, best_R, nodes


def _pair_measurements(S: NDArray, T: NDArray, A: NDArray, ext: float, eps: float, seed: int):
    """The clique-consistent pairs' difference vectors in both clouds (at most ``TIMS``, seeded), the short
    ones left out: they say little of a rotation."""
    i, j = np.nonzero(np.triu(A))
    long = np.linalg.norm(S[i] - S[j], axis=1) >= max(10 * eps, 0.1 * ext)
    i, j = i[long], j[long]
    if len(i) > TIMS:
        pick = np.random.default_rng(seed).choice(len(i), TIMS, replace=False)
        i, j = i[pick], j[pick]
    return S[i] - S[j], T[i] - T[j]


def certified_pose(
    S_all: NDArray, T_all: NDArray, F_src: NDArray, F_tgt: NDArray, eps: float, *, seed: int = 0, min_clique: int = 6
) -> tuple[Transform, Certificate]:
    """The pose of the source points ``S_all`` on the target ``T_all`` (features ``F_*``, noise bound
    ``eps``) and its certificate (see the module docstring)."""
    M = matches(F_src, F_tgt)
    S, T = S_all[M[:, 0]], T_all[M[:, 1]]
    A = consistency(S, T, eps) if len(M) >= 3 else np.zeros((len(M), len(M)), bool)
    clique = max_clique(A) if len(M) >= 3 else np.zeros(0, np.int64)

    def refuse(why: str, X=None, explained=0, bound=0, m=0, nodes=0, closed=False):
        X = np.eye(4) if X is None else X
        return X, Certificate(False, explained, bound, m, nodes, closed, len(clique), len(M), why)

    if len(clique) < min_clique:
        return refuse(
            f"only {len(clique)} mutually consistent feature matches of {len(M)} (at least {min_clique} needed)"
        )
    X, _ = gnc_tls(S[clique], T[clique], eps)
    a, b = _pair_measurements(S, T, A, float(np.linalg.norm(np.ptp(S_all, axis=0))), eps, seed)
    explained = int(np.count_nonzero(np.linalg.norm(a @ X[:3, :3].T - b, axis=1) <= 2 * eps))
    # the angle that moves a typical measurement by twice the noise: closer rotations cannot be told apart
    delta = float(max(2 * 2 * eps / max(float(np.median(np.linalg.norm(a, axis=1))), 1e-300), np.radians(2.0)))
    if delta > np.radians(30.0):
        return refuse(
            f"the matches are too coarse to tell rotations {np.degrees(delta):.0f} deg apart", X, 0, 0, len(a), 0, False
        )
    # the search only needs to prove that no distant rotation reaches the pose's count
    best, bound, closed, _, nodes = rotation_bound(
        a, b, 2 * eps, away_from=X[:3, :3], delta=delta, incumbent=max(explained - 1, 0)
    )
    far = f"rotations more than {np.degrees(delta):.1f} deg from this pose's"
    got = (X, explained, bound, len(a), nodes)
    if explained < 10:
        return refuse(f"the pose explains only {explained} of {len(a)} consistent pair measurements", *got, closed)
    if not closed:
        return refuse(
            f"the rotation search did not close within its budget: {far} may explain up to {bound} of "
            f"{len(a)} pair measurements, this pose {explained}",
            *got,
            False,
        )
    if bound >= explained:
        why = f"{far} explain up to {bound} of {len(a)} pair measurements, this pose {explained}: not unique"
        return refuse(why, *got, True)
    return X, Certificate(
        True,
        explained,
        bound,
        len(a),
        nodes,
        True,
        len(clique),
        len(M),
        f"no rotation more than {np.degrees(delta):.1f} deg from this pose's explains more than {bound} "
        f"of {len(a)} consistent pair measurements; this pose explains {explained} (clique of "
        f"{len(clique)} of {len(M)} matches)",
    )
