"""Global alignment: FPFH correspondences + RANSAC (scanqc.registration.pairwise.ransac: Open3D's algorithm, seeded),
several
hypotheses, each verified by a short ICP; the best kept and the runner-up remembered to detect ambiguity."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.neighbors import nearest
from scanqc.registration.config import AlignConfig, Convergence, IcpLevel
from scanqc.registration.icp import kernel_weights, refine_level
from scanqc.registration.kernels.o3d import cloud as _pc
from scanqc.registration.kernels.o3d import o3d
from scanqc.registration.pairwise.certified import Certificate, certified_pose
from scanqc.registration.pairwise.ransac import RansacResult, Reach, mutual_matches
from scanqc.registration.pairwise.ransac import ransac as _ransac
from scanqc.registration.transforms import Transform, apply, pose_error


@dataclass(frozen=True, eq=False)
class Hypothesis:
    T_target_source: Transform
    seed: int
    voxel: float  # voxel of the FPFH / RANSAC run that proposed it
    ransac_fitness: float
    feature_inliers: int
    score: float  # robust overlap score after the short ICP (0..1)
    fitness: float
    inlier_rmse: float


@dataclass(frozen=True, eq=False)
class GlobalResult:
    T_target_source: Transform
    hypotheses: tuple[Hypothesis, ...]  # best first
    distinct_poses: tuple[Hypothesis, ...]  # best first, each differing from every better one
    runner_up_ratio: float  # coarse score of the best *different* pose / best score (0 if none)
    time_s: float
    certificate: Certificate | None = None  # the certified stage's (``global_method="certified"``)

    @property
    def distinct(self) -> int:
        return len(self.distinct_poses)

    @property
    def best(self) -> Hypothesis:
        return self.hypotheses[0]


def score(src: CloudLevel, tgt: CloudLevel, T: Transform, dist: float) -> float:
    """Robust agreement score in [0, 1]: Tukey weight of each source point's point-to-plane
    residual (scale ``dist / 2``), zero beyond ``dist``. Surfaces that merely cross score low."""
    Sx = apply(T, src.points)
    d, j = nearest(tgt.tree, Sx, dist)
    ok = np.isfinite(d)
    w = np.zeros(len(Sx))
    if ok.any():
        r = np.einsum("ij,ij->i", Sx[ok] - tgt.points[j[ok]], tgt.normals[j[ok]])
        w[ok] = kernel_weights(r, "tukey", dist / 2)
    return float(w.mean())


def ransac(
    src: CloudLevel,
    tgt: CloudLevel,
    F_src: NDArray,
    F_tgt: NDArray,
    *,
    distance: float,
    seed: int,
    cfg: AlignConfig,
    reach: Reach | None = None,
    matches: NDArray | None = None,
) -> RansacResult:
    """One seeded RANSAC run on mutual FPFH matches (``matches``, when already found) with the edge-length and
    distance checks."""
    M = mutual_matches(F_src, F_tgt) if matches is None else matches
    return _ransac(
        src.points,
        tgt.points,
        M,
        distance,
        seed=int(seed) % (2**31),
        max_draws=cfg.ransac_max_iterations,
        confidence=cfg.ransac_confidence,
        tree=tgt.tree,
        reach=reach,
    )


def fgr(
    src: CloudLevel,
    tgt: CloudLevel,
    F_src: NDArray,
    F_tgt: NDArray,
    *,
    distance: float,
    seed: int,
    cfg: AlignConfig,
    reach: Reach | None = None,
    matches: NDArray | None = None,
) -> RansacResult:
    """Fast Global Registration (Zhou, Park, Koltun 2016; Open3D) on the FPFH matches: a graduated
    Geman-McClure objective over all matches, no sampling (``seed``, ``reach`` and ``matches`` play no part)."""
    m = o3d()
    R = m.pipelines.registration
    opt = R.FastGlobalRegistrationOption(maximum_correspondence_distance=distance, iteration_number=64)
    r = R.registration_fgr_based_on_feature_matching(
        _pc(src.points, src.normals), _pc(tgt.points, tgt.normals), _o3d_feature(F_src), _o3d_feature(F_tgt), opt
    )
    n = len(r.correspondence_set)
    return RansacResult(
        np.asarray(r.transformation, dtype=np.float64), float(r.fitness), float(r.inlier_rmse), n, len(F_src), 0, 1
    )


def _o3d_feature(F: NDArray):
    f = o3d().pipelines.registration.Feature()
    f.data = np.ascontiguousarray(F.T, dtype=np.float64)
    return f


FeatureSource = Callable[[float], tuple[CloudLevel, CloudLevel, NDArray, NDArray]]


def global_align(features_at: FeatureSource, voxel: float, *, cfg: AlignConfig, seed: int = 0) -> GlobalResult:
    """Best of up to ``cfg.hypotheses`` seeded RANSAC runs, each polished by a short point-to-plane
    ICP at ``voxel`` and scored there.

    ``features_at(v)`` gives (source level, target level, source FPFH, target FPFH) at voxel v.
    Runs alternate between the voxel and 1.5x it, so that their failure modes are independent
    (and the coarser runs are cheap); they stop as soon as ``cfg.agreeing_hypotheses`` runs agree on the best pose.
    """
    t0 = time.perf_counter()
    V = float(voxel)
    src, tgt, _, _ = features_at(V)
    dist = cfg.ransac_distance_factor * V
    level = IcpLevel(voxel=V, max_correspondence_distance=2.0 * V, max_iterations=15)
    if cfg.global_method == "certified":
        return _certified(features_at, V, level, dist, seed, t0)
    ext = float(np.linalg.norm(np.ptp(src.points, axis=0)))
    hyps: list[Hypothesis] = []
    shared: dict[float, list] = {}
    # with FGR, its (deterministic) answer comes first, then the seeded RANSAC runs as always: it is
    # one more proposer, checked by them (FGR alone lands wrong poses on 3DMatch that pass the checks)
    runs = [("fgr", -1)] * (cfg.global_method == "fgr") + [("ransac", h) for h in range(cfg.hypotheses)]
    for kind, h in runs:
        s = seed * 7919 + h if h >= 0 else -1  # -1: the FGR run (no seed)
        v = V if h % 2 == 0 or h < 0 else 1.5 * V
        s_lv, t_lv, F_src, F_tgt = features_at(v)
        propose = fgr if kind == "fgr" else ransac
        d = cfg.ransac_distance_factor * v
        if v not in shared:  # the target's reach and the matches at this voxel, for every run there
            shared[v] = [Reach(t_lv.points, d), None]
        if kind == "ransac" and shared[v][1] is None:
            shared[v][1] = mutual_matches(F_src, F_tgt)
        reach, matches = shared[v]
        r = propose(s_lv, t_lv, F_src, F_tgt, distance=d, seed=s, cfg=cfg, reach=reach, matches=matches)
        T0 = r.transformation
        T, rep = refine_level(
            src, tgt, T0, level, method="point_to_plane", kernel="tukey", trim=None, conv=Convergence()
        )
        hyps.append(
            Hypothesis(T, s, v, float(r.fitness), r.inliers, score(src, tgt, T, dist), rep.fitness, rep.inlier_rmse)
        )
        # Independent runs that land on the same best pose confirm it: stop early. (Runs that
        # found other poses stay in the list: the caller compares the best of them.)
        best = max(hyps, key=lambda x: x.score)
        agree = sum(not different(x.T_target_source, best.T_target_source, V, ext) for x in hyps)
        if agree >= cfg.agreeing_hypotheses:
            break
    hyps.sort(key=lambda x: (-x.score, x.seed))
    distinct_poses = _distinct(hyps, V, ext)
    best = hyps[0]
    runner = distinct_poses[1].score / best.score if len(distinct_poses) > 1 and best.score > 0 else 0.0
    return GlobalResult(
        best.T_target_source, tuple(hyps), tuple(distinct_poses), float(runner), time.perf_counter() - t0
    )


def _certified(
    features_at: FeatureSource, V: float, level: IcpLevel, dist: float, seed: int, t0: float
) -> GlobalResult:
    """One certified hypothesis (scanqc.registration.pairwise.certified), polished by the same short ICP."""
    src, tgt, F_src, F_tgt = features_at(V)
    T0, cert = certified_pose(src.points, tgt.points, F_src, F_tgt, dist, seed=seed)
    T, rep = refine_level(src, tgt, T0, level, method="point_to_plane", kernel="tukey", trim=None, conv=Convergence())
    h = Hypothesis(
        T,
        seed,
        V,
        cert.explained / max(cert.measurements, 1),
        cert.clique,
        score(src, tgt, T, dist),
        rep.fitness,
        rep.inlier_rmse,
    )
    return GlobalResult(T, (h,), (h,), 0.0, time.perf_counter() - t0, cert)


def _distinct(hyps: list[Hypothesis], voxel: float, extent: float) -> list[Hypothesis]:
    """Hypotheses (best first) that differ from every better one by more than 2 voxels of motion."""
    out: list[Hypothesis] = []
    for hy in hyps:
        if all(different(hy.T_target_source, d.T_target_source, voxel, extent) for d in out):
            out.append(hy)
    return out


def different(Ta: Transform, Tb: Transform, voxel: float, extent: float) -> bool:
    rot, trans = pose_error(Ta, Tb)
    # a rotation of theta moves the far side of the cloud by about theta * extent / 2
    return bool(np.radians(rot) * extent / 2 > 2 * voxel or trans > 2 * voxel)
