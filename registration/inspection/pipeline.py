"""CAD-vs-scan inspection: units -> best fit (global + robust point-to-plane against the CAD's
triangles) -> signed deviation of every scan point -> statistics, verdict, worst regions.
    result = inspect(load_points("scan.ply"), load_mesh("part.stl"), config=InspectConfig(Tolerance.symmetric(0.1)))"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.preprocess import measure_spacing
from scanqc.registration.errors import InputError, ParameterError, Problem
from scanqc.registration.gdt.results import PartInspection
from scanqc.registration.gdt.run import by_rule, realign, with_drawing
from scanqc.registration.geometry import Mesh, PointCloud
from scanqc.registration.inspection.config import InspectConfig
from scanqc.registration.inspection.deviation import DeviationField, MeshCheck, Surface
from scanqc.registration.inspection.excursion import excursion
from scanqc.registration.inspection.fit import SurfaceFit
from scanqc.registration.inspection.flexible import Flexible, flexible_field
from scanqc.registration.inspection.pose import BestFit, best_fit
from scanqc.registration.inspection.section import SectionCut, cut, section_plane
from scanqc.registration.inspection.statistics import DeviationStats, Region, Tolerance, statistics, worst_regions
from scanqc.registration.inspection.symmetry import PoseSearch
from scanqc.registration.pairwise.pipeline import Progress
from scanqc.registration.pairwise.result import RegistrationResult
from scanqc.registration.pairwise.verify import Trust
from scanqc.registration.result import PairStatus, Verdict, check_literal
from scanqc.registration.transforms import Transform, apply, apply_in_place
from scanqc.registration.units import check_scale, check_stated, factor

KEEP = object()  # rejudge: keep the inspection's own excursion limit

PoseStart = Literal["global", "as_given", "init"]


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
    symmetry: PoseSearch = field(default_factory=PoseSearch)
    part: PartInspection | None = None  # features, GD&T, sizes (a part with a B-rep or a segmented mesh)
    sections: tuple[SectionCut, ...] = ()  # one per requested section
    flexible: Flexible | None = None  # the deformation taken out (--flexible)
    problems: tuple[Problem, ...] = ()  # why it failed (coded: scanqc.registration.errors.CODES)
    notes: tuple[Problem, ...] = ()  # what a trusted inspection has to say: the mesh, the pose search, the drawing
    how: tuple[Problem, ...] = ()  # how the map was placed beyond the best fit (datums, RPS, flexible)
    pose_start: PoseStart = "global"  # the start pose: a global registration, the scan as given, or T_init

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
            "status": self.status,
            "reason": self.reason,
            "verdict": self.verdict,
            "T_cad_scan": np.asarray(self.T_cad_scan).tolist(),
            "stats": None if self.stats is None else self.stats.to_dict(),
            "tolerance": {"upper": self.tolerance.upper, "lower": self.tolerance.lower},
            "pass_pct": self.pass_pct,
            "signed": self.signed,
            "n_sign_uncertain": int(self.sign_uncertain.sum()),
            "regions": [r.to_dict() for r in self.regions],
            "alignment": None
            if a is None
            else {
                "status": a.status,
                "reason": a.reason,
                "fitness": a.fitness,
                "inlier_rmse": a.inlier_rmse,
                "overlap": a.overlap,
                "voxel_size": a.voxel_size,
                "method": a.method,
                "iterations": list(a.iterations),
            },
            "fit": None if self.fit is None else asdict(self.fit),
            "mesh_check": {**asdict(self.mesh_check), "sign_reliable": self.mesh_check.sign_reliable},
            "units": self.units,
            "timings": dict(self.timings),
            "scan_spacing": self.scan_spacing,
            "pose_start": self.pose_start,
            "symmetry": self.symmetry.to_dict(),
            "problems": [p.to_dict() for p in self.problems],
            "notes": [p.to_dict() for p in self.notes],
            **(self.part.to_dict() if self.part is not None else {"features": [], "gdt": [], "dimensions": []}),
            "sections": [c.to_dict() for c in self.sections],
            "flexible": None if self.flexible is None else self.flexible.to_dict(),
        }


def inspect(
    scan,
    cad: Mesh,
    *,
    config: InspectConfig,
    T_init: Transform | None = None,
    seed: int = 0,
    on_progress: Progress | None = None,
    on_preview=None,
    surface: Surface | None = None,
    overwrite_scan: bool = False,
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
        kind = "signed" if config.signed else "distance"
        on_preview(fit.T, lambda idx: getattr(surface.signed_distance(X[idx]), kind))
    field_ = surface.signed_distance(X, closest=bool(config.sections))  # only the sections use the closest points
    t_f = time.perf_counter()
    ref = _on_reference(X, field_, fit, surface, config, spacing, say)
    t_part = time.perf_counter() - t_f
    dev = ref.field.signed if config.signed else ref.field.distance
    t_s = time.perf_counter()
    stats = statistics(dev, config.tolerance, uncertain=ref.field.sign_uncertain)
    judged = _judge(ref.X, dev, stats, config, spacing, surface.check, ref.fit.symmetry, ref.part, ref.how)
    ok = ref.fit.trust.trusted
    verdict, reason, regions, notes = judged if ok else (None, ref.fit.trust.reason, (), ())
    sections = _sections(config, ref, dev, cad, spacing) if ok else ()
    say("done", 1.0, f"{'ok' if ok else 'failed'}: {reason}")
    timings = _timings(fit.align_s, t0, t_a, t_d, t_part, t_s, time.perf_counter())
    return InspectionResult(
        status="ok" if ok else "failed",
        reason=reason,
        verdict=verdict,
        T_cad_scan=ref.T,
        stats=stats,
        tolerance=config.tolerance,
        pass_pct=config.pass_pct,
        signed=config.signed,
        deviations=dev,
        sign_uncertain=ref.field.sign_uncertain,
        points_cad=ref.X,
        regions=regions,
        alignment=fit.alignment,
        fit=fit.surface,
        mesh_check=surface.check,
        units=units,
        timings=timings,
        config=config,
        scan_spacing=spacing,
        symmetry=fit.symmetry,
        part=ref.part if ok else None,
        sections=sections,
        flexible=ref.flexible,
        problems=() if ok else ref.fit.trust.problems,
        notes=notes,
        how=ref.how,
        pose_start="init" if T_init is not None else "as_given" if fit.symmetry.has("as_given") else "global",
    )


def _sections(config: InspectConfig, ref, dev, cad, spacing: float) -> tuple:
    thickness = max(2.0 * spacing, 1e-12)
    return tuple(
        cut(section_plane(spec), ref.X, dev, ref.field.closest, cad, thickness=thickness) for spec in config.sections
    )


def _timings(align_s, t0, t_a, t_d, t_part, t_s, t_end) -> dict:
    return {
        "align_s": align_s,
        "fit_s": t_d - t_a - align_s,
        "deviation_s": t_s - t_d - t_part,
        "stats_s": t_end - t_s,
        "features_s": t_part,
        "total_s": t_end - t0,
    }


@dataclass(frozen=True, eq=False)
class _Reference:
    """The scan on the reference the request asks for (best fit, datums, RPS; a flexible part's field taken
    out): its pose, points, deviation field, part (features and GD&T) and the coded notes on how."""

    T: Transform
    X: NDArray
    field: DeviationField
    part: PartInspection | None
    fit: BestFit
    flexible: Flexible | None
    how: tuple[Problem, ...]


def _on_reference(X, field_, fit: BestFit, surface: Surface, config: InspectConfig, spacing: float, say) -> _Reference:
    if not fit.trust.trusted:
        return _Reference(fit.T, X, field_, None, fit, None, ())
    cad, how = surface.mesh, []
    T_more, X, field_, part, note, problem = realign(X, field_, cad, surface, config, spacing, fit.surface, say)
    if note is not None:
        how.append(note)
    if problem is not None:
        fit = replace(fit, trust=Trust(trusted=False, problems=(problem,)))
    flex = None
    if config.flexible and fit.trust.trusted:
        noise = fit.surface.rms if fit.surface else 0.0
        field_, flex = flexible_field(X, field_, cad, stiffness=config.stiffness, noise=noise)
        how.append(
            Problem(
                "flexible",
                f"flexible: bending up to {flex.max_abs:.4g} (RMS {flex.rms:.4g}) taken out, stiffness "
                f"{flex.stiffness_length:.4g}",
                {"max_abs": flex.max_abs, "rms": flex.rms, "stiffness": flex.stiffness_length},
            )
        )
    return _Reference(T_more @ fit.T, X, field_, part, fit, flex, tuple(how))


def _writable(P) -> bool:
    return isinstance(P, np.ndarray) and P.dtype == np.float64 and P.flags.writeable


def _scan_in_cad_units(
    scan, cad, config: InspectConfig, *, aligning: bool = True, overwrite: bool = False
) -> tuple[NDArray, str, dict]:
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
        raise InputError(
            "the scan holds NaN or infinite coordinates (read it with scanqc.registration.load to drop them)"
        )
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


def _judge(X, dev, stats, config: InspectConfig, spacing, check, search: PoseSearch, part, how=()):
    """(verdict, reason line, worst regions, coded notes) of a trusted inspection: the share within the band, the
    mesh's and the pose search's notes, how the map was placed, and the drawing's characteristics."""
    tol, pass_pct = config.tolerance, config.pass_pct
    regions = tuple(worst_regions(X, dev, tol, radius=3 * max(spacing, 1e-12)))
    verdict = "pass" if stats.within_tolerance_pct >= pass_pct else "fail"
    reason = (
        f"{stats.within_tolerance_pct:.2f}% of {stats.n} points within [{tol.lower:g}, {tol.upper:g}] (pass at "
        f"{pass_pct:g}%)"
    )
    notes = [
        *(Problem("mesh_check", m) for m in check.messages),
        *(p for p in (search.finding, search.still_doubtful) if p is not None),
    ]  # the mesh's, the pose search's
    reason += "".join("; " + p.message for p in notes)
    reason += "".join("; " + p.message for p in how)
    if config.max_excursion is not None:
        over = excursion(X, dev, tol, config.max_excursion, config.excursion_size, spacing=max(spacing, 1e-12))
        if over is None:
            reason += f"; nothing beyond {config.max_excursion:g} times the band" + (
                f" larger than {config.excursion_size:g}" if config.excursion_size is not None else ""
            )
        else:
            verdict = "fail"
            notes.append(over)
            reason += "; " + over.message
    verdict, failing = with_drawing(part, verdict)
    if failing is not None:
        notes.append(failing)
        reason += "; " + failing.message
    return verdict, reason, regions, (*notes, *how)


def rejudge(
    result: InspectionResult,
    tolerance: Tolerance,
    *,
    pass_pct: float | None = None,
    excursion_limit=KEEP,
    decision_rule: str | None = None,
) -> InspectionResult:
    """The same inspection (pose and deviations unchanged) judged against another band, pass share,
    excursion limit (``(k, size)``, or None for none; kept when not given) or decision rule of the drawing's
    characteristics: new statistics, verdicts and worst regions, in milliseconds. A failed fit stays failed."""
    if not isinstance(tolerance, Tolerance):
        raise ParameterError("tolerance must be a Tolerance")
    k, size = (
        (result.config.max_excursion, result.config.excursion_size)
        if excursion_limit is KEEP
        else (excursion_limit or (None, None))
    )
    config = replace(
        result.config,
        tolerance=tolerance,
        pass_pct=result.pass_pct if pass_pct is None else pass_pct,
        max_excursion=k,
        excursion_size=size,
        decision_rule=decision_rule or result.config.decision_rule,
    )
    part = by_rule(result.part, config.decision_rule)
    stats = statistics(result.deviations, tolerance, uncertain=result.sign_uncertain)
    if not result.ok:
        return replace(result, tolerance=tolerance, pass_pct=config.pass_pct, stats=stats, config=config)
    verdict, reason, regions, notes = _judge(
        result.points_cad,
        result.deviations,
        stats,
        config,
        result.scan_spacing,
        result.mesh_check,
        result.symmetry,
        part,
        result.how,
    )
    return replace(
        result,
        tolerance=tolerance,
        pass_pct=config.pass_pct,
        stats=stats,
        config=config,
        regions=regions,
        verdict=verdict,
        reason=reason,
        notes=notes,
        part=part,
    )
