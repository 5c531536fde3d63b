"""Pairwise registration, one-shot (:func:`align`) or step by step (:func:`prepare` then
:func:`align_prepared`, when the UI reuses preprocessing across runs).

    preprocess -> global (FPFH + RANSAC, several hypotheses) -> coarse-to-fine ICP -> trust check
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from .config import AlignConfig, IcpLevel
from .errors import InputError
from .features import fpfh
from .geometry import Mesh, PointCloud
from .global_align import GlobalResult, different, global_align, score
from .icp import refine_levels
from .preprocess import (
    CloudLevel, auto_voxel, finite, guess_units, local_origin, make_level, measure_spacing, nearest,
)
from .result import RegistrationResult
from .transforms import Transform, apply, as_transform, invert, translation

log = logging.getLogger(__name__)

Progress = Callable[[str, float, str], None]  # (stage, fraction 0..1 of the whole job, message)


@dataclass(frozen=True, eq=False)
class PreparedCloud:
    """A cloud ready for registration: finite points shifted to a local origin, its spacing,
    and lazily built resolution levels (voxel -> CloudLevel) and FPFH features."""

    name: str
    points: NDArray[np.float64]  # (N, 3) local frame = file frame - origin
    origin: NDArray[np.float64]  # (3,)
    spacing: float
    n_input: int
    remove_outliers: bool = True
    normal_radius_factor: float = 2.0
    _levels: dict = field(default_factory=dict, repr=False)
    _features: dict = field(default_factory=dict, repr=False)

    def level(self, voxel: float, *, denoise: bool = False) -> CloudLevel:
        """The cloud at ``voxel`` (cached). ``denoise=True`` is the global stage's version: statistical
        outliers removed (when the config asks) and ball normals for FPFH."""
        key = (round(float(voxel), 12), bool(denoise and self.remove_outliers))
        if key not in self._levels:
            # the global stage's FPFH wants ball normals (2 voxels); ICP levels use 20-NN normals
            factor = self.normal_radius_factor if denoise else None
            self._levels[key] = make_level(self.points, voxel, normal_radius_factor=factor, spacing=self.spacing, denoise=key[1])
        return self._levels[key]

    def features(self, voxel: float, radius: float) -> NDArray[np.float64]:
        key = (round(float(voxel), 12), round(float(radius), 12))
        if key not in self._features:
            lv = self.level(voxel, denoise=True)
            self._features[key] = fpfh(lv.points, lv.normals, radius)
        return self._features[key]


def _as_cloud(x, *, spacing_hint: float | None, name: str) -> tuple[NDArray, str]:
    if isinstance(x, Mesh):
        s = spacing_hint or float(np.linalg.norm(np.ptp(x.vertices, axis=0))) / 400.0
        return x.sample_points(s * 0.7).points, x.name or name
    if isinstance(x, PointCloud):
        return x.points, x.name or name
    return np.asarray(x, dtype=np.float64), name


def prepare(cloud, *, config: AlignConfig = AlignConfig(), name: str = "", spacing_hint: float | None = None) -> PreparedCloud:
    """Validate and measure a cloud (PointCloud, Mesh or (N, 3) array) for registration."""
    P, nm = _as_cloud(cloud, spacing_hint=spacing_hint, name=name)
    n_in = len(P) if np.ndim(P) == 2 else 0
    try:
        P = finite(P)
    except InputError as exc:
        raise InputError(exc.reason, path=nm or None) from None
    if len(P) < 30:
        raise InputError(f"only {len(P)} finite points: too few to register", path=nm or None)
    o = local_origin(P)
    Pl = P - o
    try:
        s = measure_spacing(Pl)
    except InputError as exc:
        raise InputError(exc.reason, path=nm or None) from None
    return PreparedCloud(nm, Pl, o, s, n_in, config.remove_outliers, config.normal_radius_factor)


def choose_voxel(src: PreparedCloud, tgt: PreparedCloud, config: AlignConfig) -> float:
    """Global-stage voxel: the coarser of the two clouds' automatic voxels (see auto_voxel)."""
    if config.voxel_size is not None:
        return float(config.voxel_size)
    return max(
        auto_voxel(src.points, target_points=config.target_points, spacing=src.spacing),
        auto_voxel(tgt.points, target_points=config.target_points, spacing=tgt.spacing),
    )


def default_levels(voxel: float, finest: float) -> tuple[IcpLevel, ...]:
    """Halve the voxel from the global one down to ``finest`` (about 1.5x the point spacing)."""
    voxels = [voxel]
    while voxels[-1] / 2 > finest * 1.01 and len(voxels) < 6:
        voxels.append(voxels[-1] / 2)
    if voxels[-1] > finest * 1.3 and len(voxels) < 6:
        voxels.append(finest)
    iters = [30] * (len(voxels) - 1) + [40]
    return tuple(IcpLevel(voxel=v, max_iterations=i) for v, i in zip(voxels, iters))


def align(
    source, target, *, config: AlignConfig = AlignConfig(), seed: int = 0, T_init: Transform | None = None,
    on_progress: Progress | None = None,
) -> RegistrationResult:
    """Register ``source`` onto ``target`` (PointCloud, Mesh or (N, 3) arrays, same units).

    Returns a :class:`RegistrationResult` whose ``T_target_source`` maps source into target;
    ``status`` is "failed" (with ``reason``) when the answer cannot be trusted. With ``T_init``
    the global stage is skipped.
    """
    t0 = time.perf_counter()
    tgt = prepare(target, config=config, name="target")
    src = prepare(source, config=config, name="source", spacing_hint=tgt.spacing)
    if isinstance(target, Mesh):  # resample the mesh at the scan's density
        tgt = prepare(target, config=config, name="target", spacing_hint=src.spacing)
    return align_prepared(src, tgt, config=config, seed=seed, T_init=T_init, on_progress=on_progress, _t0=t0)


def align_prepared(
    src: PreparedCloud, tgt: PreparedCloud, *, config: AlignConfig = AlignConfig(), seed: int = 0,
    T_init: Transform | None = None, on_progress: Progress | None = None, _t0: float | None = None,
) -> RegistrationResult:
    """Registration on prepared clouds (reuses their cached levels and features)."""
    t0 = _t0 if _t0 is not None else time.perf_counter()
    say = on_progress or (lambda stage, frac, msg: None)
    if T_init is not None:
        T_init = as_transform(T_init, name="T_init")
    V = choose_voxel(src, tgt, config)
    # finest ICP level: 1.5x the spacing, but never finer than a quarter of the global voxel
    # (ring-structured LiDAR has a tiny along-ring spacing and wide gaps between rings)
    finest = min(V, max(1.5 * max(src.spacing, tgt.spacing), V / 4))
    levels = config.levels or default_levels(V, finest)
    say("preprocess", 0.05, f"voxel {V:.4g}, {len(levels)} ICP levels")
    gres: GlobalResult | None = None
    t_pre = time.perf_counter()
    if T_init is None:
        def features_at(v):
            rf = config.fpfh_radius_factor * v
            return src.level(v, denoise=True), tgt.level(v, denoise=True), src.features(v, rf), tgt.features(v, rf)

        s0, t0l, _, _ = features_at(V)
        say("global", 0.3, f"FPFH + RANSAC on {len(s0)} / {len(t0l)} points, up to {config.hypotheses} hypotheses")
        gres = global_align(features_at, V, cfg=config, seed=seed)
        T_local = gres.T_target_source
    else:
        T_local = translation(-tgt.origin) @ T_init @ translation(src.origin)
    t_glob = time.perf_counter()

    n = len(levels)
    # the global stage's (denoised) clouds serve again for an ICP level at the same voxel
    reuse = gres is not None
    src_lv = [src.level(lv.voxel, denoise=reuse and lv.voxel == V) for lv in levels]
    tgt_lv = [tgt.level(lv.voxel, denoise=reuse and lv.voxel == V) for lv in levels]
    tau = levels[-1].distance

    def run_icp(T_start, label):
        def on_level(k, rep):
            say("icp", 0.6 + 0.35 * (k + 1) / n, f"{label}level {k + 1}/{n} voxel {rep.voxel:.4g}: {rep.iterations} it, {rep.reason}")

        res = refine_levels(
            src_lv, tgt_lv, levels, T_init=T_start, method=config.method, kernel=config.kernel, trim=config.trim,
            convergence=config.convergence, on_level=on_level,
        )
        return res, score(src_lv[-1], tgt_lv[-1], res.T_target_source, tau)

    say("icp", 0.6, f"{config.method} ICP, {n} levels")
    icp, fine_score = run_icp(T_local, "")
    ambiguity = None
    if gres is not None and gres.distinct > 1 and gres.runner_up_ratio >= config.ambiguity_ratio:
        # A close runner-up at the coarse level: refine it all the way too and compare at the
        # finest level, where a nearby local minimum usually separates from the true pose.
        icp2, score2 = run_icp(gres.distinct_poses[1].T_target_source, "runner-up ")
        ext = float(np.linalg.norm(np.ptp(src_lv[-1].points, axis=0)))
        if score2 > fine_score:
            icp, icp2, fine_score, score2 = icp2, icp, score2, fine_score
        same = not different(icp.T_target_source, icp2.T_target_source, levels[-1].voxel, ext)
        ambiguity = 0.0 if same or fine_score <= 0 else score2 / fine_score
    t_icp = time.perf_counter()

    T_local = icp.T_target_source
    fine_s, fine_t = src_lv[-1], tgt_lv[-1]
    d_s, _ = nearest(fine_t.tree, apply(T_local, fine_s.points), tau)
    d_t, _ = nearest(fine_s.tree, apply(invert(T_local), fine_t.points), tau)
    ins = np.isfinite(d_s)
    fitness = float(ins.mean())
    overlap = float(np.isfinite(d_t).mean())
    rmse = float(np.sqrt(np.mean(d_s[ins] ** 2))) if ins.any() else float("inf")
    p_rmse = plane_rmse(fine_s, fine_t, T_local, tau)
    status, reason, checks = judge(fitness, overlap, rmse, p_rmse, tau, gres, ambiguity, config)
    T = translation(tgt.origin) @ T_local @ translation(-src.origin)
    say("done", 1.0, f"{status}: {reason}")
    t_end = time.perf_counter()
    diagnostics = {
        "checks": checks,
        "source": _describe(src),
        "target": _describe(tgt),
        "levels": [{"voxel": lv.voxel, "max_correspondence_distance": lv.distance, "max_iterations": lv.max_iterations} for lv in levels],
        "seed": seed,
        "global_skipped": T_init is not None,
    }
    ratio = src.spacing / tgt.spacing
    if ratio > 8 or ratio < 1 / 8:
        diagnostics["warning"] = f"point spacings differ {ratio:.3g}x: are both files in the same units?"
    timings = {
        "preprocess_s": t_pre - t0, "global_s": t_glob - t_pre, "icp_s": t_icp - t_glob, "verify_s": t_end - t_icp,
        "total_s": t_end - t0,
    }
    return RegistrationResult(
        status, reason, T, fitness, rmse, overlap, tau, V, config.method, icp.levels, gres, timings, diagnostics
    )


def _describe(p: PreparedCloud) -> dict:
    world = p.points + p.origin
    return {"name": p.name, "n_points": p.n_input, "n_finite": len(p.points), "spacing": p.spacing, "units": guess_units(world)}


def plane_rmse(src, tgt, T_local: Transform, tau: float) -> float:
    """RMS point-to-plane residual of the inlier pairs: near the scan noise when the surfaces
    coincide, near tau/sqrt(3) when they merely cross inside the inlier band."""
    Sx = apply(T_local, src.points)
    d, j = nearest(tgt.tree, Sx, tau)
    ok = np.isfinite(d)
    if not ok.any():
        return float("inf")
    r = np.einsum("ij,ij->i", Sx[ok] - tgt.points[j[ok]], tgt.normals[j[ok]])
    return float(np.sqrt(np.mean(r * r)))


def judge(
    fitness: float, overlap: float, rmse: float, plane_rmse: float, tau: float, gres: GlobalResult | None,
    ambiguity: float | None, cfg: AlignConfig,
):
    """Decide whether a registration can be trusted. Returns (status, reason, checks).

    Three independent tests, all judged at the finest level with inlier distance ``tau``:
    overlap (fitness), surface agreement (point-to-plane RMSE relative to tau: coinciding
    surfaces give residuals at the noise level, surfaces that only cross give residuals spread
    over the whole band) and, after a global stage, uniqueness: ``ambiguity`` is the fine-level
    score of the best different pose over the chosen one's (None when no close contender).
    """
    pr = plane_rmse / tau if np.isfinite(plane_rmse) else float("inf")
    checks = {
        "fitness": fitness, "min_fitness": cfg.min_fitness, "overlap": overlap,
        "rmse_ratio": rmse / tau if np.isfinite(rmse) else float("inf"),
        "plane_rmse": plane_rmse, "plane_rmse_ratio": pr, "max_plane_rmse_ratio": cfg.max_plane_rmse_ratio,
    }
    problems = []
    if fitness < cfg.min_fitness:
        problems.append(
            f"low overlap: only {100 * fitness:.1f}% of source points lie within {tau:.3g} of the target "
            f"(need {100 * cfg.min_fitness:.0f}%)"
        )
    if pr > cfg.max_plane_rmse_ratio:
        problems.append(
            f"surfaces do not coincide: point-to-plane RMSE {plane_rmse:.3g} is {pr:.2f} of the inlier distance "
            f"(need under {cfg.max_plane_rmse_ratio:.2f}; {1 / np.sqrt(3):.2f} means random crossings)"
        )
    if gres is not None:
        checks.update({
            "distinct_poses": gres.distinct, "coarse_runner_up_ratio": gres.runner_up_ratio,
            "fine_runner_up_ratio": ambiguity, "ambiguity_ratio": cfg.ambiguity_ratio,
        })
        if ambiguity is not None and ambiguity >= cfg.ambiguity_ratio:
            problems.append(
                f"ambiguous: a different pose scores {100 * ambiguity:.0f}% of the best one after full refinement "
                "(symmetric shape or too little overlap)"
            )
    if problems:
        return "failed", "; ".join(problems), checks
    return "ok", (
        f"fitness {fitness:.3f}, point-to-plane RMSE {plane_rmse:.3g} ({pr:.2f} of inlier distance {tau:.3g})"
    ), checks
