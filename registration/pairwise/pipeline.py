"""Pairwise registration, one-shot (:func:`align`) or step by step (:func:`prepare` then
:func:`align_prepared`, when the UI reuses preprocessing across runs).

    preprocess -> global (FPFH + RANSAC, several hypotheses) -> coarse-to-fine ICP -> trust check
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.preprocess import (
    auto_voxel,
    finite,
    guess_units,
    local_origin,
    make_level,
    measure_spacing,
)
from scanqc.registration.config import AlignConfig, IcpLevel
from scanqc.registration.errors import InputError, ParameterError, Problem
from scanqc.registration.geometry import Mesh, PointCloud
from scanqc.registration.icp import refine_levels
from scanqc.registration.kernels.blas import single_blas
from scanqc.registration.pairwise.fpfh import fpfh
from scanqc.registration.pairwise.global_stage import GlobalResult, different, global_align, score
from scanqc.registration.pairwise.result import RegistrationResult
from scanqc.registration.pairwise.verify import Trust, measure, verify
from scanqc.registration.result import PairStatus
from scanqc.registration.transforms import Transform, as_transform, translation

log = logging.getLogger(__name__)

Progress = Callable[[str, float, str], None]  # (stage, fraction 0..1 of the whole job, message)


class LevelCache:
    """Memo of a prepared cloud's derived data (resolution levels, FPFH features), filled on first
    use. It is the one mutable part of a :class:`PreparedCloud`, and says so."""

    def __init__(self) -> None:
        self.levels: dict = {}
        self.features: dict = {}


@dataclass(frozen=True, eq=False)
class PreparedCloud:
    """A cloud ready for registration: finite points shifted to a local origin, its spacing, and
    (through ``cache``) lazily built resolution levels (voxel -> CloudLevel) and FPFH features."""

    name: str
    points: NDArray[np.float64]  # (N, 3) local frame = file frame - origin
    origin: NDArray[np.float64]  # (3,)
    spacing: float
    n_input: int
    remove_outliers: bool = True
    normal_radius_factor: float = 2.0
    colors: NDArray[np.float64] | None = None  # (N, 3) in [0, 1], row for row with ``points``; None: no colour
    cache: LevelCache = field(default_factory=LevelCache, repr=False, compare=False)

    def level(self, voxel: float, *, denoise: bool = False) -> CloudLevel:
        """The cloud at ``voxel`` (cached). ``denoise=True`` is the global stage's version: statistical
        outliers removed (when the config asks) and ball normals for FPFH."""
        key = (round(float(voxel), 12), bool(denoise and self.remove_outliers))
        if key not in self.cache.levels:
            # the global stage's FPFH wants ball normals (2 voxels); ICP levels use 20-NN normals
            factor = self.normal_radius_factor if denoise else None
            self.cache.levels[key] = make_level(
                self.points,
                voxel,
                normal_radius_factor=factor,
                spacing=self.spacing,
                denoise=key[1],
                colors=self.colors,
            )
        return self.cache.levels[key]

    def features(self, voxel: float, radius: float) -> NDArray[np.float64]:
        key = (round(float(voxel), 12), round(float(radius), 12))
        if key not in self.cache.features:
            lv = self.level(voxel, denoise=True)
            self.cache.features[key] = fpfh(lv.points, lv.normals, radius, tree=lv.tree)
        return self.cache.features[key]


def _as_cloud(x, *, spacing_hint: float | None, name: str) -> tuple[NDArray, NDArray | None, str]:
    """Points, colours (or None) and name of a cloud, a mesh (sampled) or an array."""
    if isinstance(x, Mesh):
        s = spacing_hint or float(np.linalg.norm(np.ptp(x.vertices, axis=0))) / 400.0
        c = x.sample_points(s * 0.7)
        return c.points, c.colors, x.name or name
    if isinstance(x, PointCloud):
        return x.points, x.colors, x.name or name
    return np.asarray(x, dtype=np.float64), None, name


def _colors_for(config: AlignConfig, C, P_all: NDArray, n_finite: int) -> NDArray | None:
    """The colours of the finite points, in [0, 1], when the method uses them (colored ICP)."""
    if config.method != "colored" or C is None or len(C) != len(P_all):
        return None
    C = np.asarray(C, dtype=np.float64)[:, :3]
    if n_finite < len(P_all):
        C = C[np.all(np.isfinite(P_all), axis=1)]
    return np.clip(np.nan_to_num(C), 0.0, 1.0)


def prepare(
    cloud, *, config: AlignConfig = AlignConfig(), name: str = "", spacing_hint: float | None = None
) -> PreparedCloud:
    """Validate and measure a cloud (PointCloud, Mesh or (N, 3) array) for registration."""
    P, C, nm = _as_cloud(cloud, spacing_hint=spacing_hint, name=name)
    n_in = len(P) if np.ndim(P) == 2 else 0
    try:
        P_all, P = P, finite(P)
    except InputError as exc:
        raise InputError(exc.reason, path=nm or None) from None
    C = _colors_for(config, C, P_all, len(P))
    if len(P) < 30:
        raise InputError(f"only {len(P)} finite points: too few to register", path=nm or None)
    o = local_origin(P)
    Pl = P - o
    try:
        s = measure_spacing(Pl)
    except InputError as exc:
        raise InputError(exc.reason, path=nm or None) from None
    return PreparedCloud(
        name=nm,
        points=Pl,
        origin=o,
        spacing=s,
        n_input=n_in,
        remove_outliers=config.remove_outliers,
        normal_radius_factor=config.normal_radius_factor,
        colors=C,
    )


def check_given_voxels(config: AlignConfig, spacings) -> None:
    """Refuse a voxel given finer than half the finest cloud's point spacing: no point is merged, normals (two
    voxels) and features (five) find no neighbours, and the search runs on every point for nothing (the
    bunny at 1e-300 ran for minutes). Usually a voxel in the wrong units."""
    finest = min(float(s) for s in spacings)
    given = [("voxel_size", config.voxel_size)] + [
        (f"ICP level {i} voxel", lv.voxel) for i, lv in enumerate(config.levels or ())
    ]
    for name, v in given:
        if v is not None and v < 0.5 * finest:
            raise ParameterError(
                f"{name} {v:.4g} is finer than half the point spacing ({finest:.4g}): no point would be merged "
                "and no normal found (a voxel in other units? leave it out to have it chosen)"
            )


def choose_voxel(src: PreparedCloud, tgt: PreparedCloud, config: AlignConfig) -> float:
    """Global-stage voxel: the coarser of the two clouds' automatic voxels (see auto_voxel)."""
    check_given_voxels(config, (src.spacing, tgt.spacing))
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


@single_blas
def align(
    source,
    target,
    *,
    config: AlignConfig = AlignConfig(),
    seed: int = 0,
    T_init: Transform | None = None,
    on_progress: Progress | None = None,
) -> RegistrationResult:
    """Register ``source`` onto ``target`` (PointCloud, Mesh or (N, 3) arrays, same units).

    Returns a :class:`RegistrationResult` whose ``T_target_source`` maps source into target;
    ``status`` is "failed" (with ``reason``) when the answer cannot be trusted. With ``T_init``
    the global stage is skipped.
    """
    t0 = time.perf_counter()
    if isinstance(target, Mesh) and not isinstance(source, Mesh):  # the mesh sampled once, as finely as needed
        src = prepare(source, config=config, name="source")
        tgt = prepare(target, config=config, name="target", spacing_hint=mesh_spacing(src, config))
    else:
        tgt = prepare(target, config=config, name="target")
        src = prepare(source, config=config, name="source", spacing_hint=tgt.spacing)
        if isinstance(target, Mesh):  # resample the mesh at the scan's density
            tgt = prepare(target, config=config, name="target", spacing_hint=src.spacing)
    return align_prepared(src, tgt, config=config, seed=seed, T_init=T_init, on_progress=on_progress, _t0=t0)


def mesh_spacing(src: PreparedCloud, config: AlignConfig) -> float:
    """The spacing to sample a mesh target at: the scan's, but no finer than an eighth of the global
    voxel (the finest ICP level is at least a quarter of it, so every level still sees two or more
    samples a voxel; a 10 M-point scan no longer makes the CAD a 2 M-point cloud)."""
    V = config.voxel_size or auto_voxel(src.points, target_points=config.target_points, spacing=src.spacing)
    return max(src.spacing, V / 8)


def finest_voxel(voxel: float, spacings) -> float:
    """Finest ICP voxel: 1.5x the coarser spacing, never finer than a quarter of the global voxel
    (ring-structured LiDAR has a tiny along-ring spacing and wide gaps between rings)."""
    return min(voxel, max(1.5 * max(spacings), voxel / 4))


@single_blas
def align_prepared(
    src: PreparedCloud,
    tgt: PreparedCloud,
    *,
    config: AlignConfig = AlignConfig(),
    seed: int = 0,
    T_init: Transform | None = None,
    on_progress: Progress | None = None,
    _t0: float | None = None,
) -> RegistrationResult:
    """Registration on prepared clouds (reuses their cached levels and features).

    start pose (global stage, or T_init) -> coarse-to-fine ICP (and the close runner-up) -> verify
    """
    t0 = _t0 if _t0 is not None else time.perf_counter()
    say = on_progress or (lambda stage, frac, msg: None)
    if config.method == "colored":
        for p in (src, tgt):
            if p.colors is None:
                raise InputError(
                    "colored ICP needs colours on both clouds, and this one has none (use point_to_plane)",
                    path=p.name or None,
                )
    if T_init is not None:
        T_init = as_transform(T_init, name="T_init")
    V = choose_voxel(src, tgt, config)
    levels = config.levels or default_levels(V, finest_voxel(V, (src.spacing, tgt.spacing)))
    say("preprocess", 0.05, f"voxel {V:.4g}, {len(levels)} ICP levels")
    t_pre = time.perf_counter()
    if T_init is None:
        gres = _global_stage(src, tgt, V, config, seed, say)
        T_local = gres.T_target_source
    else:
        gres, T_local = None, translation(-tgt.origin) @ T_init @ translation(src.origin)
    t_glob = time.perf_counter()
    # the global stage's (denoised) clouds serve again for an ICP level at the same voxel
    src_lv = [src.level(lv.voxel, denoise=gres is not None and lv.voxel == V) for lv in levels]
    tgt_lv = [tgt.level(lv.voxel, denoise=gres is not None and lv.voxel == V) for lv in levels]
    icp, ambiguity, runner = _refine(src_lv, tgt_lv, levels, T_local, gres, config, say)
    t_icp = time.perf_counter()
    tau = levels[-1].distance
    agreement = measure(src_lv[-1], tgt_lv[-1], icp.T_target_source, tau)
    trust = judge(agreement, gres, ambiguity, config)
    status: PairStatus = "ok" if trust.trusted else "failed"
    reason = (
        trust.reason
        if not trust.trusted
        else (
            f"fitness {agreement.fitness:.3f}, point-to-plane RMSE {agreement.plane_rmse:.3g} "
            f"({agreement.plane_ratio:.2f} of inlier distance {tau:.3g})"
        )
    )
    say("done", 1.0, f"{status}: {reason}")
    t_end = time.perf_counter()
    return RegistrationResult(
        status=status,
        reason=reason,
        problems=trust.problems,
        T_target_source=translation(tgt.origin) @ icp.T_target_source @ translation(-src.origin),
        fitness=agreement.fitness,
        inlier_rmse=agreement.rmse,
        overlap=agreement.overlap,
        inlier_distance=tau,
        voxel_size=V,
        method=config.method,
        icp_levels=icp.levels,
        global_stage=gres,
        global_method=config.global_method,
        timings={
            "preprocess_s": t_pre - t0,
            "global_s": t_glob - t_pre,
            "icp_s": t_icp - t_glob,
            "verify_s": t_end - t_icp,
            "total_s": t_end - t0,
        },
        diagnostics=_diagnostics(src, tgt, levels, trust, seed, T_init is not None),
        runner_up=None if runner is None else translation(tgt.origin) @ runner @ translation(-src.origin),
    )


@single_blas
def global_poses(src: PreparedCloud, tgt: PreparedCloud, *, config: AlignConfig = AlignConfig(), seed: int = 0) -> list:
    """Every distinct pose the global stage alone proposes (each after its short ICP; no coarse-to-fine levels,
    no verdict), in the clouds' file frames, best first: start poses for a caller that judges them itself."""
    g = _global_stage(src, tgt, choose_voxel(src, tgt, config), config, seed, lambda *a: None)
    return [translation(tgt.origin) @ h.T_target_source @ translation(-src.origin) for h in g.distinct_poses]


def _global_stage(
    src: PreparedCloud, tgt: PreparedCloud, V: float, config: AlignConfig, seed: int, say
) -> GlobalResult:
    def features_at(v):
        rf = config.fpfh_radius_factor * v
        return src.level(v, denoise=True), tgt.level(v, denoise=True), src.features(v, rf), tgt.features(v, rf)

    s0, t0l, _, _ = features_at(V)
    say("global", 0.3, f"FPFH + RANSAC on {len(s0)} / {len(t0l)} points, up to {config.hypotheses} hypotheses")
    return global_align(features_at, V, cfg=config, seed=seed)


def _refine(src_lv, tgt_lv, levels, T_local, gres, config: AlignConfig, say):
    """Coarse-to-fine ICP from the start pose. A close runner-up of the global stage is refined all the
    way too and compared at the finest level, where a nearby local minimum usually separates from the
    true pose; returns the better result, the ambiguity (runner-up score / best, None when none) and the
    other refined pose (local frames; None when none was refined or both landed on one pose)."""
    n, tau = len(levels), levels[-1].distance

    def run(T_start, label):
        def on_level(k, rep):
            say(
                "icp",
                0.6 + 0.35 * (k + 1) / n,
                f"{label}level {k + 1}/{n} voxel {rep.voxel:.4g}: {rep.iterations} it, {rep.reason}",
            )

        res = refine_levels(
            src_lv,
            tgt_lv,
            levels,
            T_init=T_start,
            method=config.method,
            kernel=config.kernel,
            trim=config.trim,
            convergence=config.convergence,
            on_level=on_level,
        )
        return res, score(src_lv[-1], tgt_lv[-1], res.T_target_source, tau)

    say("icp", 0.6, f"{config.method} ICP, {n} levels")
    icp, best = run(T_local, "")
    if gres is None or gres.distinct < 2 or gres.runner_up_ratio < config.ambiguity_ratio:
        return icp, None, None
    icp2, second = run(gres.distinct_poses[1].T_target_source, "runner-up ")
    ext = float(np.linalg.norm(np.ptp(src_lv[-1].points, axis=0)))
    if second > best:
        icp, icp2, best, second = icp2, icp, second, best
    same = not different(icp.T_target_source, icp2.T_target_source, levels[-1].voxel, ext)
    return icp, (0.0 if same or best <= 0 else second / best), (None if same else icp2.T_target_source)


def _diagnostics(src, tgt, levels, trust: Trust, seed: int, global_skipped: bool) -> dict:
    out = {
        "checks": trust.checks,
        "source": _describe(src),
        "target": _describe(tgt),
        "levels": [
            {"voxel": lv.voxel, "max_correspondence_distance": lv.distance, "max_iterations": lv.max_iterations}
            for lv in levels
        ],
        "seed": seed,
        "global_skipped": global_skipped,
    }
    ratio = src.spacing / tgt.spacing
    if ratio > 8 or ratio < 1 / 8:
        out["warning"] = f"point spacings differ {ratio:.3g}x: are both files in the same units?"
    return out


def _describe(p: PreparedCloud) -> dict:
    # the extent does not depend on the origin: the local points serve (no copy of a large cloud)
    return {
        "name": p.name,
        "n_points": p.n_input,
        "n_finite": len(p.points),
        "spacing": p.spacing,
        "units": guess_units(p.points),
    }


def judge(a, gres: GlobalResult | None, ambiguity: float | None, cfg: AlignConfig) -> Trust:
    """Decide whether a registration can be trusted: the trust rule (:func:`scanqc.registration.pairwise.verify.verify`)
    and, after a global stage, uniqueness: ``ambiguity`` is the fine-level score of the best different
    pose over the chosen one's (None when no close contender)."""
    trust = verify(a, min_fitness=cfg.min_fitness, max_plane_rmse_ratio=cfg.max_plane_rmse_ratio)
    if gres is None:
        return trust
    checks = {
        **trust.checks,
        "distinct_poses": gres.distinct,
        "coarse_runner_up_ratio": gres.runner_up_ratio,
        "fine_runner_up_ratio": ambiguity,
        "ambiguity_ratio": cfg.ambiguity_ratio,
    }
    problems: list[Problem] = list(trust.problems)
    cert = gres.certificate
    if cert is not None:
        checks["certificate"] = cert.to_dict()
        if not cert.certified:
            problems.append(
                Problem("not_certified", f"the global pose is not certified: {cert.reason}", cert.to_dict())
            )
    ambiguous = ambiguity is not None and ambiguity >= cfg.ambiguity_ratio
    checks["only_ambiguous"] = bool(
        ambiguous and not problems
    )  # every other check held (a caller with a finer judge may go on)
    if ambiguity is not None and ambiguous:
        problems.append(
            Problem(
                "ambiguous",
                f"ambiguous: a different pose scores {100 * ambiguity:.0f}% of the best one after full refinement "
                "(symmetric shape or too little overlap)",
                {"runner_up_ratio": ambiguity, "ambiguity_ratio": cfg.ambiguity_ratio},
            )
        )
    return Trust(trusted=not problems, problems=tuple(problems), checks=checks)
