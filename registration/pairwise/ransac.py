"""RANSAC on feature matches, as Open3D's ``registration_ransac_based_on_feature_matching`` does it, without
Open3D: mutual nearest FPFH matches, three drawn at a time, the edge-length and distance checks, every draw
that passes them judged on the whole cloud (the share of source points with a target point within the
distance), the best kept by that share (then by RMSE), and the number of draws cut to what the confidence
needs once a hypothesis explains enough matches.

What differs is only how the same answer is reached: the draws and checks run in numpy batches, and a
hypothesis is judged on the cloud only when an exact upper bound on its share (:class:`Reach`, a grid of the
cells near the target) does not already rule it out of beating the best so far: such a hypothesis could never
have replaced the best in Open3D's loop either. Its draws come from numpy's seeded generator instead of
Open3D's (whose two threads make even a seeded run vary), so single runs differ; over many runs the shares
found have the same distribution (checked in tests/test_ransac.py against Open3D's own call).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.neighbors import Tree, bounds
from scanqc.registration.cloud.preprocess import sorted_unique


@dataclass(frozen=True, eq=False)
class RansacResult:
    transformation: NDArray[np.float64]  # 4 x 4, target <- source
    fitness: float  # share of source points with a target point within the distance
    inlier_rmse: float  # RMS distance of those points to their nearest target point
    inliers: int  # how many they are
    matches: int  # feature matches drawn from
    draws: int  # draws made before the confidence (or the cap) stopped the search
    judged: int  # hypotheses judged on the whole cloud


def mutual_matches(F_src: NDArray, F_tgt: NDArray, *, min_ratio: float = 0.1) -> NDArray[np.int64]:
    """(M, 2) index pairs (source, target) whose features are each other's nearest (Euclidean), in source
    order; when fewer than ``min_ratio`` of the source points have one, every source point's nearest target
    feature instead (Open3D's rule, its ratio as the float32 it keeps)."""
    A = np.ascontiguousarray(F_src, dtype=np.float64)
    B = np.ascontiguousarray(F_tgt, dtype=np.float64)
    if len(A) == 0 or len(B) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    st, ts = _nearest_rows(A, B)
    i = np.arange(len(A))
    mutual = ts[st] == i
    if int(mutual.sum()) < int(np.float32(min_ratio) * len(A)):
        mutual[:] = True
    return np.stack([i[mutual], st[mutual]], axis=1)


def _nearest_rows(A: NDArray, B: NDArray, cells: int = 1 << 23) -> tuple[NDArray, NDArray]:
    """Nearest row of B for each row of A, and of A for each row of B, in blocks of rows of at most ``cells``
    distances: each block's squared distances by one float32 product (three to four times faster than
    float64's), then every row whose runner-up is within that product's rounding of its nearest is decided
    on the distances summed directly in float64, so that the answer is the exact nearest (lowest index first)."""
    A32, B32 = A.astype(np.float32), B.astype(np.float32)
    return _nearest_of(A, B, A32, B32, cells), _nearest_of(B, A, B32, A32, cells)


def _nearest_of(Q: NDArray, R: NDArray, Q32: NDArray, R32: NDArray, cells: int) -> NDArray[np.int64]:
    qq, rr = np.einsum("ij,ij->i", Q, Q), np.einsum("ij,ij->i", R, R)
    # a float32 dot product of d terms is off by at most about d * 2^-24 of |q|^2 + |r|^2 (with margin)
    err = 4.0 * Q.shape[1] * 2.0**-24 * (qq + rr.max())
    rr32 = rr.astype(np.float32)
    out = np.empty(len(Q), dtype=np.int64)
    step = max(1, cells // max(len(R), 1))
    for s in range(0, len(Q), step):
        D = Q32[s : s + step] @ R32.T
        D *= -2.0
        D += rr32[None, :]  # + |q|^2, the same along a row, changes no row's order
        rows = np.arange(len(D))
        j = np.argmin(D, axis=1)
        first = D[rows, j]
        D[rows, j] = np.inf
        close = D.min(axis=1) <= first + 2.0 * err[s : s + step]
        D[rows, j] = first
        for r in np.flatnonzero(close):
            cand = np.flatnonzero(D[r] <= first[r] + 2.0 * err[s + r])
            j[r] = cand[np.argmin(((R[cand] - Q[s + r]) ** 2).sum(axis=1))]
        out[s : s + step] = j
    return out


class Reach:
    """The cells of a grid (a third of ``distance`` wide) that lie within ``distance`` of some target point:
    a source point outside them has no target point within ``distance``, so the count of a moved cloud's
    points inside them bounds its inliers from above. Each target cell marks the cells whose boxes come
    within ``distance`` of its box, and a cell more (a ball of cells, not a cube: the bound stays within
    about two distances of the surface)."""

    def __init__(self, target: NDArray, distance: float, per_distance: int = 3, most: int = 4_000_000) -> None:
        P = np.asarray(target, dtype=np.float64)
        low, high = bounds(P)
        c, ext = distance / per_distance, high - low
        r = per_distance + 2  # cells of dilation
        while np.prod(np.floor(ext / c) + 2 * r + 4) > most:  # a wide cloud: coarser cells, still a bound
            c *= 1.5
            r = int(np.ceil(distance / c)) + 2
        self.c, self.lo = c, low - (r + 1) * c
        cells = np.floor((P - self.lo) / c).astype(np.int64)
        self.shape = np.floor((high - self.lo) / c).astype(np.int64) + r + 2
        self.strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)
        occupied = sorted_unique(cells @ self.strides)
        o = np.arange(-r, r + 1)
        O = np.stack(np.meshgrid(o, o, o, indexing="ij"), axis=-1).reshape(-1, 3)
        # the least distance between the two cells' boxes, per axis, less one cell more: a moved point's cell
        # index, rounded, may be one off near a cell's face, and it must still count
        gap = np.maximum(np.abs(O) - 2, 0) * c
        O = O[(gap**2).sum(axis=1) <= distance**2]
        flat = np.zeros(int(np.prod(self.shape)), dtype=bool)
        flat[(occupied[:, None] + (O @ self.strides)[None, :]).ravel()] = True
        self.flat = flat

    def inside(self, S: NDArray, R: NDArray, t: NDArray) -> NDArray[np.bool_]:
        """(B, N): whether each point of ``R[b] S + t[b]`` lies in a marked cell (R (B, 3, 3), t (B, 3))."""
        K = np.matmul(S[None], np.swapaxes(R, 1, 2) / self.c)
        K += ((t - self.lo) / self.c)[:, None, :]
        np.floor(K, out=K)
        np.clip(K, 0, self.shape - 1, out=K)  # off the grid: onto its unmarked margin
        Ki = K.astype(np.int64)
        flat = Ki[..., 0] * self.strides[0] + Ki[..., 1] * self.strides[1] + Ki[..., 2]
        return self.flat[flat]


def ransac(
    S: NDArray,
    T: NDArray,
    matches: NDArray,
    distance: float,
    *,
    seed: int,
    max_draws: int = 100_000,
    confidence: float = 0.999,
    tree: Tree | None = None,
    reach: Reach | None = None,
    batch: int = 2048,
) -> RansacResult:
    """The best rigid pose by RANSAC over ``matches`` ((M, 2) rows of S and T), Open3D's way (module doc):
    three matches a draw, uniformly with repetition; the edge-length (0.9) and distance checks; each
    surviving hypothesis judged on all of S against T (``tree`` and ``reach`` of T, built when not given);
    the draws cut to log(1 - confidence) / log(1 - w^3) when a new best explains a share w of the matches."""
    S, T = np.asarray(S, dtype=np.float64), np.asarray(T, dtype=np.float64)
    M = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    if len(M) < 3 or not distance > 0 or len(S) == 0:
        return RansacResult(np.eye(4), 0.0, 0.0, 0, len(M), 0, 0)
    tree = tree if tree is not None else Tree(T)
    reach = reach if reach is not None else Reach(T, distance)
    rng = np.random.default_rng(seed)
    search = _Search(S, T, M, distance, confidence, max_draws)
    done = 0
    while done < min(search.limit, max_draws):
        n = min(batch, max_draws - done)
        draws, R, t = _checked(S, T, M, rng.integers(0, len(M), size=(n, 3)), distance)
        for lo in range(0, len(draws), 32):  # the bound for a few hypotheses at a time, in draw order
            hi = min(lo + 32, len(draws))
            if done + draws[lo] >= search.limit:
                break
            near = reach.inside(S, R[lo:hi], t[lo:hi])
            bound = np.count_nonzero(near, axis=1)
            for q in range(lo, hi):
                if done + draws[q] >= search.limit:
                    break
                if bound[q - lo] >= max(search.count, 1):
                    search.judge(R[q], t[q], near[q - lo], tree)
        done += n
    return search.result(min(done, search.limit))


def _checked(S: NDArray, T: NDArray, M: NDArray, draws: NDArray, distance: float):
    """The draws (indices into ``draws``) whose three matches pass the edge-length check and whose pose
    (Kabsch) brings each source point within ``distance`` of its match, with those poses."""
    pair = M[draws]  # (n, 3, 2)
    Ps, Pt = S[pair[..., 0]], T[pair[..., 1]]
    ok = np.ones(len(draws), dtype=bool)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        ds = np.linalg.norm(Ps[:, a] - Ps[:, b], axis=1)
        dt = np.linalg.norm(Pt[:, a] - Pt[:, b], axis=1)
        ok &= ~((ds < 0.9 * dt) | (dt < 0.9 * ds))
    idx = np.flatnonzero(ok)
    R, t = kabsch(Ps[idx], Pt[idx])
    moved = np.matmul(Ps[idx], np.swapaxes(R, 1, 2)) + t[:, None, :]
    near = np.all(np.linalg.norm(Pt[idx] - moved, axis=2) <= distance, axis=1)
    return idx[near], R[near], t[near]


def kabsch(A: NDArray, B: NDArray) -> tuple[NDArray, NDArray]:
    """Rotations R (n, 3, 3) and translations t (n, 3) that best map the point sets A[i] onto B[i] (each
    (k, 3)) in the least-squares sense, with no scaling and no reflection (Umeyama's method)."""
    ca, cb = A.mean(axis=1), B.mean(axis=1)
    H = np.einsum("nki,nkj->nij", B - cb[:, None], A - ca[:, None])
    U, _, Vt = np.linalg.svd(H)
    U[:, :, 2] *= np.where(np.linalg.det(U) * np.linalg.det(Vt) < 0, -1.0, 1.0)[:, None]
    R = U @ Vt
    return R, cb - np.einsum("nij,nj->ni", R, ca)


class _Search:
    """The best hypothesis so far and the draw limit it implies."""

    def __init__(self, S, T, M, distance, confidence, max_draws) -> None:
        self.S, self.T, self.M, self.distance = S, T, M, distance
        self.log_miss = np.log1p(-confidence) if confidence < 1 else -np.inf
        self.limit = max_draws
        self.count, self.rmse, self.pose, self.judged = 0, np.inf, np.eye(4), 0

    def judge(self, R: NDArray, t: NDArray, near: NDArray, tree: Tree) -> None:
        """Judge one hypothesis on the whole cloud (the points ``near`` the target: no other can be within the
        distance); keep it if it is better (more inliers, else a lower RMSE)."""
        self.judged += 1
        X = self.S @ R.T + t
        d2 = tree.nearest_squared(X[near])
        hit = d2 < self.distance**2
        count = int(hit.sum())
        rmse = float(np.sqrt(d2[hit].sum() / count)) if count else 0.0
        if not (count > self.count or (count == self.count and count > 0 and rmse < self.rmse)):
            return
        self.count, self.rmse = count, rmse
        self.pose = np.eye(4)
        self.pose[:3, :3], self.pose[:3, 3] = R, t
        w = float(np.mean(((X[self.M[:, 0]] - self.T[self.M[:, 1]]) ** 2).sum(axis=1) < self.distance**2))
        with np.errstate(divide="ignore"):
            need = self.log_miss / np.log1p(-(w**3)) if w < 1 else 0.0
        if 0 <= need < self.limit:
            self.limit = int(np.ceil(need))

    def result(self, draws: int) -> RansacResult:
        fit = self.count / len(self.S)
        return RansacResult(
            self.pose, fit, self.rmse if self.count else 0.0, self.count, len(self.M), draws, self.judged
        )
