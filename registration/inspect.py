"""CAD-vs-scan inspection: units -> best fit (global + robust point-to-plane against the CAD's
triangles) -> signed deviation of every scan point -> statistics, verdict, worst regions.
    result = inspect(load_points("scan.ply"), load_mesh("part.stl"), config=InspectConfig(Tolerance.symmetric(0.1)))"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .config import ALIGN_POINTS, FIT_STOP, AlignConfig, _positive
from .deviation import DeviationStats, MeshCheck, Region, Surface, Tolerance, statistics, worst_regions
from .errors import InputError, ParameterError
from .geometry import Mesh, PointCloud
from .icp import Pairs, kernel_weights, robust_step
from .pipeline import Progress, align
from .preprocess import measure_spacing, random_subset
from .result import PairStatus, RegistrationResult, Verdict, check_literal
from .gdt.rps import rps_point
from .section import cut, section_plane
from .transforms import Transform, apply, as_transform, make_transform, pose_error, rotation_angle_deg
from .units import check_scale, factor
from .verify import Agreement, Trust, verify


@dataclass(frozen=True)
class InspectConfig:
    """tolerance : accepted deviation band (CAD units after unit conversion)
    pass_pct : the part passes when at least this share of points is within tolerance
    signed : False reports unsigned distances (the band is then [0, upper])
    scan_units / cad_units : say the units; when both are None a mismatch is detected and refused
    fit_points : scan points used by the surface fit (seeded subset); deviations use all
    """

    tolerance: Tolerance
    pass_pct: float = 99.5
    signed: bool = True
    scan_units: str | None = None
    cad_units: str | None = None
    align: AlignConfig = field(default_factory=AlignConfig)
    fit_points: int = 60_000
    fit_iterations: int = 60
    min_fit_inliers: float = 0.5
    symmetry_ratio: float = 0.99  # a twin pose scoring within 1 % of the chosen one makes the fit ambiguous
    features: bool = True  # measure the B-rep features and judge the PMI (a STEP part)
    decision_rule: str = "simple"  # or "iso14253": conformance proven with the expanded uncertainty
    sections: tuple[str, ...] = ()  # "z=12.5" or "px,py,pz,nx,ny,nz" (registration.section)
    reference: str = "best-fit"  # "datums": the drawing's datum frame (a STEP part with PMI); "rps": the rps points
    rps: tuple[str, ...] = ()  # RPS points "x,y,z" or "x,y,z,dx,dy,dz" (registration.gdt.rps)
    form_filter: int = 16  # > 1: form zones after a low-pass over that many neighbouring points (0: the raw zone)
    flexible: bool = False  # the nominal deformed toward the scan by a smooth field (registration.flexible)
    stiffness: float | None = None  # the field's stiffness length (CAD units); None: a tenth of the part's diagonal

    def __post_init__(self) -> None:
        if not isinstance(self.tolerance, Tolerance):
            raise ParameterError("tolerance must be a Tolerance")
        if not isinstance(self.pass_pct, (int, float)) or not 0 < self.pass_pct <= 100:
            raise ParameterError(f"pass_pct must be in (0, 100], got {self.pass_pct!r}")
        if not self.signed and self.tolerance.lower > 0:
            raise ParameterError("unsigned deviations need a band starting at or below 0")
        for u in (self.scan_units, self.cad_units):
            if u is not None:
                factor(u, "mm")  # validates the name
        object.__setattr__(self, "sections", tuple(self.sections))
        for spec in self.sections:
            section_plane(spec)  # validates it
        if self.reference not in ("best-fit", "datums", "rps"):
            raise ParameterError(f"reference must be 'best-fit', 'datums' or 'rps', got {self.reference!r}")
        object.__setattr__(self, "rps", tuple(self.rps))
        if (self.reference == "rps") != bool(self.rps):
            raise ParameterError("an RPS alignment takes its reference points (at least 3), and only it does")
        for spec in self.rps:
            rps_point(spec)
        if not isinstance(self.form_filter, int) or not 0 <= self.form_filter <= 1000:
            raise ParameterError(f"form_filter must be an int in [0, 1000] (0: off), got {self.form_filter!r}")
        _positive("stiffness", self.stiffness, allow_none=True)
        if self.reference == "datums" and not self.features:
            raise ParameterError("a datum alignment measures the datum features: it needs features on")
        if self.decision_rule not in ("simple", "iso14253"):
            raise ParameterError(f"decision_rule must be 'simple' or 'iso14253', got {self.decision_rule!r}")
        if not isinstance(self.fit_points, int) or self.fit_points < 100:
            raise ParameterError("fit_points must be an int >= 100")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["tolerance"] = {"upper": self.tolerance.upper, "lower": self.tolerance.lower}
        return d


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


@dataclass(frozen=True, eq=False)
class InspectionResult:
    """status : "ok" or "failed" (the fit could not be trusted: no verdict then); verdict : "pass" / "fail".
    deviations, sign_uncertain, points_cad : per scan point, in the input order, CAD frame and units."""

    status: PairStatus
    reason: str
    verdict: Verdict | None
    T_cad_scan: Transform
    # the judgement
    stats: DeviationStats | None
    tolerance: Tolerance
    pass_pct: float
    signed: bool
    # per scan point
    deviations: NDArray[np.float64]
    sign_uncertain: NDArray[np.bool_]
    points_cad: NDArray[np.float64]
    regions: tuple[Region, ...]
    # how the pose was found, and the CAD's own checks
    alignment: RegistrationResult | None
    fit: SurfaceFit | None
    mesh_check: MeshCheck
    units: dict
    timings: dict
    config: InspectConfig
    scan_spacing: float = 0.0
    symmetry: dict = field(default_factory=dict)
    part: object | None = None  # registration.gdt.part.PartInspection: features, GD&T, sizes (a STEP part)
    sections: tuple = ()  # registration.section.SectionCut per requested section
    flexible: object | None = None  # registration.flexible.Flexible: the deformation taken out (--flexible)

    def __post_init__(self) -> None:
        check_literal("status", self.status, PairStatus)
        if self.verdict is not None:
            check_literal("verdict", self.verdict, Verdict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        a = self.alignment
        return {
            "status": self.status, "reason": self.reason, "verdict": self.verdict,
            "T_cad_scan": np.asarray(self.T_cad_scan).tolist(),
            "stats": None if self.stats is None else self.stats.to_dict(),
            "tolerance": {"upper": self.tolerance.upper, "lower": self.tolerance.lower},
            "pass_pct": self.pass_pct, "signed": self.signed,
            "n_sign_uncertain": int(self.sign_uncertain.sum()),
            "regions": [r.to_dict() for r in self.regions],
            "alignment": None if a is None else {
                "status": a.status, "reason": a.reason, "fitness": a.fitness, "inlier_rmse": a.inlier_rmse,
                "overlap": a.overlap, "voxel_size": a.voxel_size, "method": a.method, "iterations": list(a.iterations),
            },
            "fit": None if self.fit is None else asdict(self.fit),
            "mesh_check": {**asdict(self.mesh_check), "sign_reliable": self.mesh_check.sign_reliable},
            "units": self.units, "timings": dict(self.timings), "scan_spacing": self.scan_spacing,
            "symmetry": self.symmetry,
            **(self.part.to_dict() if self.part is not None else {"features": [], "gdt": [], "dimensions": []}),
            "sections": [c.to_dict() for c in self.sections],
            "flexible": None if self.flexible is None else self.flexible.to_dict(),
        }


def surface_pairs(surface: Surface, X: NDArray, gate: float) -> tuple[Pairs, int]:
    """Exact closest points on the CAD triangles for moved scan points ``X`` (mesh frame), as ICP
    core pairs (face normals; on a STEP part's analytic faces the exact surface's foot and normal),
    those beyond ``gate`` dropped; also returns how many were queried."""
    c = surface.closest(X)
    q, normals = surface.exact_feet(X, c["q"] + surface.origin, c["face"])
    d = np.linalg.norm(X - q, axis=1)
    ok = np.flatnonzero(d < gate)
    return Pairs(X[ok], q[ok], normals[ok], d[ok], ok), len(X)


def fit_to_surface(
    points: NDArray, surface: Surface, T_init: Transform, *, gate: float, iterations: int = 60, max_points: int = 60_000,
    seed: int = 0,
) -> tuple[Transform, SurfaceFit]:
    """Robust point-to-plane ICP of ``points`` against the mesh triangles themselves.

    Each iteration finds every point's closest point on the surface (exact), and takes the ICP
    core's robust Gauss-Newton step (:func:`registration.icp.robust_step`) on the Tukey-weighted
    plane residuals; the kernel scale is 4.685 x the residuals' robust sigma (1.4826 MAD), so
    defects that stand out of the noise get no weight and cannot pull the fit. Pairs beyond
    ``gate`` are ignored.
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
        # solve about the surface centre for conditioning
        step = robust_step(pairs, "point_to_plane", kernel="tukey", gate=gate, floor=1e-9 * ext, center=surface.origin)
        w, r, scale = step.weights, step.residuals, step.scale
        inl = float(np.count_nonzero(w > 0) / n)
        rms = float(np.sqrt(np.average(r * r, weights=w))) if w.sum() > 0 else float("inf")
        T = step.dT @ T
        if rotation_angle_deg(step.dT[:3, :3]) < FIT_STOP[1] and np.linalg.norm(step.dT[:3, 3]) < FIT_STOP[0] * ext:
            reason = "transform_change"
            break
    fit = SurfaceFit(iterations=it, reason=reason, inlier_fraction=inl, rms=rms, kernel_scale=scale, n_points=len(P),
                     time_s=time.perf_counter() - t0)
    return T, fit


def _robust_score(P: NDArray, surface: Surface, T: Transform, scale: float, gate: float) -> float:
    """Mean Tukey weight (fixed scale) of the plane residuals: comparable across candidate poses."""
    pairs, n = surface_pairs(surface, apply(T, P), gate)
    return float(kernel_weights(pairs.residuals("point_to_plane"), "tukey", scale).sum() / max(n, 1))


def _score_of(cands, T) -> float:
    return next(s for _, Tc, _, s in cands if Tc is T)


def resolve_symmetry(
    P: NDArray, surface: Surface, T: Transform, fit: SurfaceFit, *, gate: float, config: InspectConfig, seed: int = 0,
) -> tuple[Transform, SurfaceFit, dict]:
    """Machined parts are often nearly symmetric (a plate with holes looks the same turned over), and a
    fit can settle in the twin pose, where only the asymmetric features disagree. Try the three
    half-turns about the CAD's principal axes, refit each, keep the pose the robust score prefers, and
    report when two different poses cannot be told apart."""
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
        Tq, fq = fit_to_surface(probe, surface, T_start, gate=gate, iterations=10, max_points=3000, seed=seed)
        if _robust_score(probe, surface, Tq, scale, gate) < 0.8 * best_probe[0]:
            return Tq, fq, _robust_score(sub, surface, Tq, scale, gate)
        Tk, fk = fit_to_surface(sub, surface, Tq, gate=gate, iterations=40, max_points=10000, seed=seed)
        return Tk, fk, _robust_score(sub, surface, Tk, scale, gate)

    best_probe = [_robust_score(probe, surface, T, scale, gate)]
    cands = [("as fitted", T, fit, _robust_score(sub, surface, T, scale, gate))]
    flips = [make_transform(None, c) @ make_transform(2 * np.outer(a, a) - np.eye(3)) @ make_transform(None, -c) for a in axes]
    # Search the half-turns from the best pose so far, and again from any better one (a first fit
    # that is only near a twin lands, after one turn, near another twin rather than on the truth).
    frontier, label = T, "as fitted"
    for _round in range(3):
        found = []
        for k, Fk in enumerate(flips):
            name = f"{label} + half-turn about principal axis {k + 1}" if label != "as fitted" else f"half-turn about principal axis {k + 1}"
            Tk, fk, sk = refit(Fk @ frontier)
            found.append((name, Tk, fk, sk))
            best_probe[0] = max(best_probe[0], _robust_score(probe, surface, Tk, scale, gate))
        cands += found
        cands.sort(key=lambda x: -x[3])
        if cands[0][1] is frontier or all(x[3] <= _score_of(cands, frontier) + 1e-12 for x in found):
            break
        label, frontier = cands[0][0], cands[0][1]
    name, Tb, fb, sb = cands[0]
    info: dict = {"candidates": [{"pose": n, "score": s} for n, _, _, s in cands]}
    if name != "as fitted":  # a twin pose fits better: refine it fully
        Tb, fb = fit_to_surface(P, surface, Tb, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed)
        info["message"] = f"the first fit had settled in a symmetric twin pose; {name} fits better and was kept"
    ext = float(np.linalg.norm(np.ptp(V, axis=0)))
    for n2, T2, _, s2 in cands[1:]:
        rot, trans = pose_error(T2, Tb)
        if (rot > 1.0 or trans > 0.01 * ext) and s2 >= config.symmetry_ratio * sb:
            info["ambiguous"] = True
            info["message"] = (
                f"ambiguous: the part is (nearly) symmetric and the {n2} pose fits as well as the chosen one "
                f"({s2:.4f} vs {sb:.4f}); give the part's orientation (an initial transform)"
            )
            break
    return Tb, fb, info


def inspect(
    scan, cad: Mesh, *, config: InspectConfig, T_init: Transform | None = None, seed: int = 0,
    on_progress: Progress | None = None, on_preview=None, surface: Surface | None = None,
) -> InspectionResult:
    """Inspect a scan (PointCloud or (N, 3) array) against a CAD mesh. See the module docstring.

        units -> best fit (global + surface fit + symmetric twins, or from T_init) -> trust -> deviations -> verdict

    ``on_preview(T_cad_scan, measure)``: once a trusted best fit is found, before the map, features, GD&T and
    verdict, where the map will be final (best-fit reference, rigid part); ``measure(idx)`` gives those scan
    points' deviations at once (a front end draws the points it shows early). ``surface``: ``Surface(cad)``, when
    the caller built it already (the command builds it while the scan is read)."""
    t0 = time.perf_counter()
    say = on_progress or (lambda stage, frac, msg: None)
    P, name, units = _scan_in_cad_units(scan, cad, config)
    say("prepare", 0.02, "checking the CAD mesh")
    if surface is None or surface.mesh is not cad:
        surface = Surface(cad)
    spacing = measure_spacing(P) if len(P) > 1 else 0.0
    t_a = time.perf_counter()
    fit = best_fit(P, surface, config=config, T_init=T_init, seed=seed, say=say)
    t_d = time.perf_counter()
    say("deviation", 0.75, f"signed distance of {len(P)} points to {len(cad.faces)} triangles")
    X = apply(fit.T, P)
    if on_preview and fit.trust.trusted and config.reference == "best-fit" and not config.flexible:
        on_preview(fit.T, lambda idx: getattr(surface.signed_distance(X[idx]), "signed" if config.signed else "distance"))
    field_ = surface.signed_distance(X, closest=bool(config.sections))  # only the sections use the closest points
    t_f = time.perf_counter()
    T, part, note = fit.T, None, ""
    if fit.trust.trusted:
        from .gdt.run import realign

        T_more, X, field_, part, note, problem = realign(X, field_, cad, surface, config, spacing, fit.surface, say)
        T = T_more @ fit.T
        if problem:
            fit = replace(fit, trust=Trust(trusted=False, problems=(problem,)))
    t_part = time.perf_counter() - t_f
    flex = None
    if config.flexible and fit.trust.trusted:
        from .flexible import flexible_field

        field_, flex = flexible_field(X, field_, cad, stiffness=config.stiffness, noise=fit.surface.rms)
        note += f"; flexible: bending up to {flex.max_abs:.4g} (RMS {flex.rms:.4g}) taken out, stiffness {flex.stiffness_length:.4g}"
    dev = field_.signed if config.signed else field_.distance
    t_s = time.perf_counter()
    stats = statistics(dev, config.tolerance, uncertain=field_.sign_uncertain)
    if fit.trust.trusted:
        regions, verdict, reason = _judge(X, dev, stats, config, spacing, surface.check.messages, fit.symmetry)
        from .gdt.run import with_drawing

        verdict, reason = with_drawing(part, verdict, reason + note)
        status = "ok"
    else:
        status, verdict, reason, regions, part = "failed", None, fit.trust.reason, (), None
    sections = tuple(cut(section_plane(spec), X, dev, field_.closest, cad, thickness=max(2.0 * spacing, 1e-12))
                     for spec in config.sections) if fit.trust.trusted else ()
    say("done", 1.0, f"{status}: {reason}")
    t_end = time.perf_counter()
    return InspectionResult(
        status=status, reason=reason, verdict=verdict, T_cad_scan=T, stats=stats, tolerance=config.tolerance,
        pass_pct=config.pass_pct, signed=config.signed, deviations=dev, sign_uncertain=field_.sign_uncertain, points_cad=X,
        regions=regions, alignment=fit.alignment, fit=fit.surface, mesh_check=surface.check, units=units,
        timings={"align_s": fit.align_s, "fit_s": t_d - t_a - fit.align_s, "deviation_s": t_s - t_d - t_part, "stats_s": t_end - t_s,
                 "features_s": t_part, "total_s": t_end - t0},
        config=config, scan_spacing=spacing, symmetry=fit.symmetry, part=part, sections=sections, flexible=flex,
    )


def _scan_in_cad_units(scan, cad, config: InspectConfig) -> tuple[NDArray, str, dict]:
    """The scan's points scaled into the CAD's units; refuses a scale that does not fit the CAD when
    the scan's unit is not stated."""
    if not isinstance(cad, Mesh):
        raise InputError("the CAD must be a triangle mesh (STL, OBJ, OFF, PLY with faces, GLB, STEP)")
    name = scan.name if isinstance(scan, PointCloud) else "scan"
    raw = scan.points if isinstance(scan, PointCloud) else np.asarray(scan, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] != 3 or len(raw) == 0:
        raise InputError("the scan holds no points", path=name if name != "scan" else None)
    if not np.isfinite(np.add.reduce(raw, axis=None)) and not np.all(np.isfinite(raw)):  # the sum: one pass, no mask
        raise InputError("the scan holds NaN or infinite coordinates (read it with registration.load to drop them)")
    su, cu = config.scan_units, config.cad_units or cad.units
    k = factor(su or cu or "mm", cu or su or "mm")
    P = raw if k == 1.0 else raw * k  # never written: no copy of ten million points for nothing
    units = {"scan_units": su, "cad_units": cu, "scale_applied": k}
    if su is None:
        units.update(check_scale(P, cad.vertices, scan_name=name, cad_name=cad.name or "CAD"))
    return P, name, units


@dataclass(frozen=True, eq=False)
class BestFit:
    """The pose of the scan in the CAD frame and how it was reached and judged."""

    T: Transform
    trust: Trust
    alignment: RegistrationResult | None
    surface: SurfaceFit | None
    symmetry: dict
    align_s: float


def best_fit(P: NDArray, surface: Surface, *, config: InspectConfig, T_init: Transform | None, seed: int, say) -> BestFit:
    """Global alignment to the CAD (skipped with ``T_init``), the robust surface fit, the symmetric-twin
    search (never with a given orientation: it is the datum), then the trust rule on the fit."""
    t0 = time.perf_counter()
    cad = surface.mesh
    if T_init is None:
        say("align", 0.05, "global alignment to the CAD")
        A = P if len(P) <= ALIGN_POINTS else P[random_subset(len(P), ALIGN_POINTS, seed)]
        alignment = align(A, cad, config=config.align, seed=seed, on_progress=lambda st, f, m: say("align", 0.05 + 0.45 * f, m))
        T0, gate = alignment.T_target_source, 3 * alignment.inlier_distance
    else:
        alignment = None
        T0, gate = as_transform(T_init, name="T_init"), 0.05 * float(np.linalg.norm(np.ptp(cad.vertices, axis=0)))
    align_s = time.perf_counter() - t0
    if alignment is not None and not alignment.ok:
        trust = Trust(trusted=False, problems=(f"alignment to the CAD failed: {alignment.reason}",))
        return BestFit(T=T0, trust=trust, alignment=alignment, surface=None, symmetry={}, align_s=align_s)
    say("fit", 0.55, "robust fit against the CAD surface")
    T, fit = fit_to_surface(P, surface, T0, gate=gate, iterations=config.fit_iterations, max_points=config.fit_points, seed=seed)
    symmetry: dict = {}
    if T_init is None:
        say("fit", 0.65, "checking the part's symmetric poses")
        T, fit, symmetry = resolve_symmetry(P, surface, T, fit, gate=gate, config=config, seed=seed)
    if symmetry.get("ambiguous"):
        trust = Trust(trusted=False, problems=(symmetry["message"],))
    else:
        # the Tukey kernel already bounds the fit's residuals: the overlap is what is judged
        agreement = Agreement(fitness=fit.inlier_fraction, overlap=float("nan"), rmse=fit.rms, plane_rmse=fit.rms, tau=gate)
        trust = verify(agreement, min_fitness=config.min_fit_inliers, max_plane_rmse_ratio=None,
                       points="the scan's points", of="the CAD surface", hint=": wrong part, wrong units or no overlap")
    return BestFit(T=T, trust=trust, alignment=alignment, surface=fit, symmetry=symmetry, align_s=align_s)


def _judge(X, dev, stats, config: InspectConfig, spacing, check_messages, symmetry):
    """Worst regions, verdict and the reason line of a trusted inspection."""
    tol, pass_pct = config.tolerance, config.pass_pct
    regions = tuple(worst_regions(X, dev, tol, radius=3 * max(spacing, 1e-12)))
    verdict = "pass" if stats.within_tolerance_pct >= pass_pct else "fail"
    reason = f"{stats.within_tolerance_pct:.2f}% of {stats.n} points within [{tol.lower:g}, {tol.upper:g}] (pass at {pass_pct:g}%)"
    notes = [*check_messages, *([symmetry["message"]] if symmetry.get("message") else [])]  # the mesh's, the twins'
    reason += "".join("; " + m for m in notes)
    return regions, verdict, reason


def rejudge(result: InspectionResult, tolerance: Tolerance, *, pass_pct: float | None = None) -> InspectionResult:
    """The same inspection (pose and deviations unchanged) judged against another band or pass
    share: new statistics, verdict and worst regions, in milliseconds. A failed fit stays failed."""
    if not isinstance(tolerance, Tolerance):
        raise ParameterError("tolerance must be a Tolerance")
    config = replace(result.config, tolerance=tolerance, pass_pct=result.pass_pct if pass_pct is None else pass_pct)
    stats = statistics(result.deviations, tolerance, uncertain=result.sign_uncertain)
    if not result.ok:
        return replace(result, tolerance=tolerance, pass_pct=config.pass_pct, stats=stats, config=config)
    regions, verdict, reason = _judge(result.points_cad, result.deviations, stats, config, result.scan_spacing,
                                      result.mesh_check.messages, result.symmetry)
    from .gdt.run import with_drawing

    verdict, reason = with_drawing(result.part, verdict, reason)
    return replace(result, tolerance=tolerance, pass_pct=config.pass_pct, stats=stats, config=config, regions=regions,
                   verdict=verdict, reason=reason)
