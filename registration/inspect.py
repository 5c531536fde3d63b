"""CAD-vs-scan inspection: units -> best fit (global + robust point-to-plane against the CAD's
triangles) -> signed deviation of every scan point -> statistics, verdict, worst regions.
    result = inspect(load_points("scan.ply"), load_mesh("part.stl"), config=InspectConfig(Tolerance.symmetric(0.1)))"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .config import AlignConfig, _positive
from .deviation import DeviationStats, MeshCheck, Region, Surface, Tolerance, statistics, worst_regions
from .errors import InputError, ParameterError
from .geometry import Mesh, PointCloud
from .pipeline import Progress
from .preprocess import measure_spacing
from .result import PairStatus, RegistrationResult, Verdict, check_literal
from .gdt.rps import rps_point
from .section import cut, section_plane
from .transforms import Transform, apply, apply_in_place
from .units import check_scale, check_stated, factor
from .surface_fit import SurfaceFit, best_fit
from .verify import Trust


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


def inspect(
    scan, cad: Mesh, *, config: InspectConfig, T_init: Transform | None = None, seed: int = 0,
    on_progress: Progress | None = None, on_preview=None, surface: Surface | None = None, overwrite_scan: bool = False,
) -> InspectionResult:
    """Inspect a scan (PointCloud or (N, 3) array) against a CAD mesh. See the module docstring.

        units -> best fit (global + surface fit + symmetric twins, or from T_init) -> trust -> deviations -> verdict

    ``on_preview(T_cad_scan, measure)``: once a trusted best fit is found, before the map, features, GD&T and
    verdict, where the map will be final (best-fit reference, rigid part); ``measure(idx)`` gives those scan
    points' deviations at once (a front end draws the points it shows early). ``surface``: ``Surface(cad)``, when
    the caller built it already (the command builds it while the scan is read). ``overwrite_scan``: the scan's
    points array (when it is a writable float64 one) may be overwritten, scaled into the CAD's units and moved
    into its frame, and become the result's ``points_cad`` (the command passes it for a cloud it read itself:
    no second array the size of the scan), even when the inspection then raises."""
    t0 = time.perf_counter()
    say = on_progress or (lambda stage, frac, msg: None)
    P, name, units = _scan_in_cad_units(scan, cad, config, aligning=T_init is None, overwrite=overwrite_scan)
    say("prepare", 0.02, "checking the CAD mesh")
    if surface is None or surface.mesh is not cad:
        surface = Surface(cad)
    spacing = measure_spacing(P) if len(P) > 1 else 0.0
    t_a = time.perf_counter()
    fit = best_fit(P, surface, config=config, T_init=T_init, seed=seed, say=say)
    t_d = time.perf_counter()
    say("deviation", 0.75, f"signed distance of {len(P)} points to {len(cad.faces)} triangles")
    X = apply_in_place(fit.T, P) if overwrite_scan and _writable(P) else apply(fit.T, P)  # (P is not used after)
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


def _writable(P) -> bool:
    return isinstance(P, np.ndarray) and P.dtype == np.float64 and P.flags.writeable


def _scan_in_cad_units(scan, cad, config: InspectConfig, *, aligning: bool = True,
                       overwrite: bool = False) -> tuple[NDArray, str, dict]:
    """The scan's points scaled into the CAD's units (``overwrite``: in place where they can be); refuses a
    scale that does not fit the CAD when the scan's unit is not stated, and (``aligning``: no known pose) a
    stated one that makes the scan no view of the part."""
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
    if k == 1.0:
        P = raw  # never written unless the caller allows it: no copy of ten million points for nothing
    else:
        P = np.multiply(raw, k, out=raw) if overwrite and _writable(raw) else raw * k
    units = {"scan_units": su, "cad_units": cu, "scale_applied": k}
    if su is None:
        units.update(check_scale(P, cad.vertices, scan_name=name, cad_name=cad.name or "CAD"))
    elif aligning:
        units.update(check_stated(P, cad.vertices, su, cu or su, scan_name=name, cad_name=cad.name or "CAD"))
    return P, name, units


def _judge(X, dev, stats, config: InspectConfig, spacing, check_messages, symmetry):
    """Worst regions, verdict and the reason line of a trusted inspection."""
    tol, pass_pct = config.tolerance, config.pass_pct
    regions = tuple(worst_regions(X, dev, tol, radius=3 * max(spacing, 1e-12)))
    verdict = "pass" if stats.within_tolerance_pct >= pass_pct else "fail"
    reason = f"{stats.within_tolerance_pct:.2f}% of {stats.n} points within [{tol.lower:g}, {tol.upper:g}] (pass at {pass_pct:g}%)"
    notes = [*check_messages, *(symmetry[k] for k in ("message", "still_doubtful") if symmetry.get(k))]  # the mesh's, the pose search's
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
