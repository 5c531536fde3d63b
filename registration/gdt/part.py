"""Feature inspection of a part: its features measured, its PMI judged (see the package modules)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.gdt import evaluate as ev
from scanqc.registration.gdt import features as feats
from scanqc.registration.gdt import lines, sizes
from scanqc.registration.gdt.context import Context
from scanqc.registration.gdt.results import VERDICT_ORDER, Characteristic, DatumFrame, PartInspection, SizeCheck

DECISION_RULES = ("simple", "iso14253")


def _form_uncertainty(f, seed: int = 0, rounds: int = 200) -> float | None:
    """Standard uncertainty of a zone value: the bootstrap of the range of the fit's residuals (the
    points resampled with replacement, the geometry kept). A resample of n points keeps the point of
    rank k from the top with probability ~ exp(-k) - exp(-k-1), so the ranks are drawn directly
    (-log U, capped at 63) instead of resampling n points 200 times."""
    r = f.fit.residuals
    if len(r) < 10:
        return None
    k = min(64, len(r) // 2)
    lo, hi = np.sort(np.partition(r, k)[:k]), np.sort(np.partition(r, len(r) - k)[len(r) - k :])[::-1]
    u = np.random.default_rng(seed).random((rounds, 2))
    top, bottom = (np.minimum(np.floor(-np.log(u[:, i])).astype(int), k - 1) for i in (0, 1))
    return float(np.std(hi[top] - lo[bottom], ddof=1))


def _one_feature(
    k: int, g: tuple, X: NDArray, mesh, owned: dict, beyond: dict, band: float, tris: dict, form_filter: int = 0
) -> feats.Feature:
    kind, nominal = feats.nominal_of(
        mesh.brep, mesh, g, np.concatenate([tris.get(i, np.zeros(0, np.int64)) for i in g])
    )
    idx = owned.get(g[0], np.zeros(0, np.int64))
    lost = beyond.get(g[0], 0)
    if lost > 0.05 * (lost + len(idx)) and lost >= 10:  # a fit of what is left would look nominal: refuse it
        fit, form, reason = (
            None,
            None,
            (
                f"{lost} of its {lost + len(idx)} points lie farther than {band:.4g} from it: "
                "the feature is displaced beyond the assignment band (or not this part)"
            ),
        )
    elif kind == "freeform":
        fit, form, reason = None, None, "freeform: deviations only"
    else:
        fit, form, reason = feats.measure(kind, nominal, X[idx], form_filter=form_filter)
    f = feats.Feature(id=f"F{k}", kind=kind, faces=g, nominal=nominal, points=idx, fit=fit, form=form, reason=reason)
    if fit is not None and form is not None:
        f = feats.Feature(**{**f.__dict__, "form_u": _form_uncertainty(f)})
    return f


def measure_features(
    X: NDArray, dev: NDArray, triangle: NDArray, mesh, *, band: float, margin: float, form_filter: int = 0
) -> list[feats.Feature]:
    """Every feature of the part, fitted on the scan points assigned to it."""
    groups = feats.group_faces(mesh.brep, mesh)
    owned, beyond = feats.assign(X, dev, triangle, mesh.brep, mesh, groups, band=band, margin=margin)
    tf = mesh.brep.triangle_face
    order = np.argsort(tf, kind="stable")
    cuts = np.flatnonzero(np.diff(tf[order])) + 1
    tris = {int(tf[c[0]]): c for c in np.split(order, cuts) if len(c)}  # face -> its triangles
    return [_one_feature(k, g, X, mesh, owned, beyond, band, tris, form_filter) for k, g in enumerate(groups, start=1)]


def judge_tolerance(tol, ctx: Context, rule: str) -> Characteristic:
    fs = ctx.features_of(tol.faces)
    row = Characteristic(
        name=tol.name,
        kind=tol.kind,
        tolerance=tol.tolerance,
        datums=tuple(tol.datums),
        faces=tuple(tol.faces),
        features=tuple(f.id for f in fs),
        zone_diameter=tol.diameter_zone,
        material=tol.material,
        modifiers=tuple(tol.modifiers),
        supplemental=tuple(e.kind for e in tol.elements) + tuple(tol.unread),
    )
    try:
        value, u, note = _evaluate(tol, fs, ctx)
    except (np.linalg.LinAlgError, ValueError) as e:
        value, u, note = None, None, f"could not be evaluated ({e})"
    if value is None:
        return replace(row, reason=note)
    limit = tol.tolerance
    if tol.material:
        hole = any(not ctx.mesh.brep.face(fc).outward for f in fs for fc in f.faces if f.kind == "cylinder")
        b, why = ev.bonus(tol, fs[0], ctx.pmi.dimensions, hole)
        limit += b
        note = "; ".join(x for x in (note, why) if x)
    return replace(
        row,
        measured=float(value),
        uncertainty=float(u),
        tolerance_applied=float(limit),
        verdict=ev.decide(value, u, limit, rule=rule),
        reason=note,
        method=tolerance_method(tol.kind, ctx.form_filter),
    )


FORM_KINDS = ("flatness", "straightness", "circularity", "cylindricity")


def tolerance_method(kind: str, form_filter: int) -> str:
    """How a GD&T value is had, in words: a form is a minimum zone (Chebyshev), after the low-pass when one
    is set; orientation, location, runout and profile are the zone about the datums simulated on the scan."""
    if kind in FORM_KINDS:
        return "minimum-zone" + (f" after a low-pass over {form_filter} points" if form_filter > 1 else "")
    if kind.startswith("profile"):
        return "twice the largest deviation from the nominal, on the datums"
    return "zone about the simulated datums"


def _evaluate(tol, fs, ctx: Context):
    """(value, standard uncertainty, note) of one tolerance over its features, or (None, None, why)."""
    if not tol.faces and (tol.elements or tol.unread):
        from scanqc.registration.gdt.elements import judge_on_elements

        return judge_on_elements(tol, ctx)
    if not fs:
        return None, None, "its faces are not in the part"
    missing = [f for f in fs if f.fit is None and f.kind != "freeform"]
    if missing:
        return None, None, f"{missing[0].id}: {missing[0].reason}"
    if tol.kind in ("flatness", "cylindricity"):
        want = "plane" if tol.kind == "flatness" else "cylinder"
        if any(f.kind != want or f.form is None for f in fs):
            return None, None, f"{tol.kind} applies to a {want}; its feature is a {fs[0].kind}"
        return max(f.form for f in fs), max(f.form_u or 0.0 for f in fs), ""
    if tol.kind == "straightness":
        return lines.judge_straightness(tol, fs, ctx.X, ctx.form_filter)
    if tol.kind == "circularity":
        vals = [ev.circularity_of(ctx.X[f.points], f.fit) for f in fs if f.fit is not None]
        vals = [v for v in vals if v is not None]
        return (
            (max(vals), max((f.form_u or 0.0) for f in fs), "largest of 5 cross-sections")
            if vals
            else (None, None, "too few points per cross-section")
        )
    if not tol.datums and tol.kind.startswith("profile"):
        P = ctx.points(fs)
        return 2.0 * float(np.max(np.abs(ctx.dev[P]))), ctx.fit_u, "best fit (no datums)"
    if not tol.datums:
        return None, None, f"a {tol.kind.replace('_', ' ')} tolerance needs datums and names none"
    fr = ctx.frame(tuple(tol.datums))
    if not fr.ok:
        return None, None, fr.why
    T, u_datum, free, got = fr.value
    note = ("free: " + ", ".join(free)) if free else ""
    if tol.kind == "symmetry":
        value, u, why = lines.judge_symmetry(fs, ctx.X, T, u_datum, ctx.spacing)
        return value, u, "; ".join(x for x in (note, why) if x)
    if tol.kind == "position" and ev.opposed(fs):  # a slot or tab: the centre plane is located, not each side
        u_f = float(np.hypot(fs[0].fit.u["location"], fs[1].fit.u["location"])) / 2
        return (
            ev.width_location(fs, ctx.X, T),
            2.0 * float(np.hypot(u_f, u_datum)),
            "; ".join(x for x in (note, "width feature: its centre plane") if x),
        )
    vals, us = [], []  # (zone values are twice a distance: their uncertainty is twice the distance's)
    for f in fs:
        P = ctx.X[f.points]
        u_f = f.fit.u.get("location", 0.0) if f.fit is not None else ctx.fit_u
        if tol.kind in ("perpendicularity", "parallelism", "angularity"):
            v = ev.orientation(tol.kind, f, P, T, got[0][0].direction, len(tol.datums) == 1)
        elif tol.kind in ("position", "concentricity", "coaxiality"):
            v = ev.location(f, P, T, ctx.surface)
        elif tol.kind in ("circular_runout", "total_runout"):
            g = got[0][0]
            v = ev.runout(tol.kind, f, P, T, g.point, g.direction)
        elif tol.kind.startswith("profile"):
            v = 2.0 * float(np.max(np.abs(ctx.surface.signed_distance(ev.moved(P, T), parity_check=False).signed)))
            note = "; ".join(
                x
                for x in (
                    note,
                    "profile of a line judged over the whole surface" if tol.kind == "profile_of_line" else "",
                )
                if x
            )
        else:
            return None, None, f"{tol.kind} is not supported"
        vals.append(v)
        us.append(np.hypot(u_f, u_datum) * 2.0)
    return max(vals), float(us[int(np.argmax(vals))]), note


UNTOLERANCED = (
    "no tolerance in the file (a basic or reference dimension, or one a general note covers): measured, not judged"
)


def judge_dimension(dim, ctx: Context, rule: str) -> SizeCheck:
    if dim.lower is None:  # measured all the same, as a nominal to compare with: nothing to judge it against
        row = judge_dimension(replace(dim, lower=0.0, upper=0.0), ctx, rule)
        why = UNTOLERANCED if row.measured is not None else f"{UNTOLERANCED.split(':')[0]}; {row.reason}"
        return replace(row, lower=None, upper=None, verdict="not evaluated", reason=why)
    row = SizeCheck(
        name=dim.name,
        kind=dim.kind,
        nominal=dim.value,
        lower=dim.lower,
        upper=dim.upper,
        faces=tuple(tuple(s) for s in dim.faces),
    )
    fs = ctx.features_of(dim.faces[0]) if dim.faces else []
    row = replace(row, features=tuple(dict.fromkeys(f.id for faces in dim.faces for f in ctx.features_of(faces))))
    lo, hi = dim.value - dim.lower, dim.value + dim.upper
    named = ctx.size_methods.get(dim.name)
    if dim.kind in ("diameter", "radius") and fs and fs[0].fit is not None and "diameter" in fs[0].fit.params:
        f = fs[0]
        k = 1.0 if dim.kind == "diameter" else 0.5
        method = named or sizes.default_method(ctx.standard, f.nominal.get("internal"))
        value, u, why, local = sizes.measure_diameter(f, ctx.X, method, lo / k, hi / k)
        row = replace(row, method=method, local=None if local is None else (k * local[0], k * local[1]))
        if value is None:
            return replace(row, reason=why)
        value, u = k * value, k * u
    elif dim.kind in ("thickness", "distance", "angle_between") and (len(dim.faces) == 2 or len(fs) >= 2):
        method = "least-squares" if dim.kind != "angle_between" else "least-squares (the features' directions)"
        value, u, why = (_angle if dim.kind == "angle_between" else _distance)(dim, ctx)
        if value is None:
            return replace(row, reason=why)
        if dim.kind != "angle_between":
            local = _two_point_widths(dim, ctx)
            row = replace(row, local=local)
            if named == "two-point" and local is not None:
                method, value = "two-point", sizes.nearer_a_limit(np.asarray(local), lo, hi)
            elif (env := _envelope_width(dim, ctx, named)) is not None:
                method, value, u, why = env
                if value is None:
                    return replace(row, method=method, reason=why)
        row = replace(row, method=method)
    else:
        if dim.kind not in ("diameter", "radius"):
            why = f"{dim.kind} dimensions are not measured yet"
        else:
            why = f"{fs[0].id}: {fs[0].reason}" if fs and fs[0].reason else "its feature has no measured size"
        return replace(row, reason=why)
    return replace(row, measured=value, uncertainty=u, verdict=ev.decide(value, u, hi, lo, rule=rule))


def _envelope_width(dim, ctx: Context, named: str | None):
    """(method, width, uncertainty, why) of a width between two opposite planes by its mating envelope, where
    the drawing's standard (ASME: a slot's widest gauge, a tab's narrowest caliper) or the plan asks for one;
    None where least squares stands (ISO's default, or faces that do not face each other or away)."""
    sets = dim.faces if len(dim.faces) == 2 else (dim.faces[0][:1], dim.faces[0][1:])
    a, b = ctx.features_of(sets[0]), ctx.features_of(sets[1])
    if not a or not b or not ev.opposed([a[0], b[0]]) or not len(a[0].points) or not len(b[0].points):
        return None
    n = np.asarray(a[0].nominal["normal"], float)  # outward: a slot's faces look at each other
    internal = float((np.asarray(b[0].nominal["point"]) - np.asarray(a[0].nominal["point"])) @ n) > 0
    method = named or sizes.default_method(ctx.standard, internal)
    if method not in ("max-inscribed", "min-circumscribed"):
        return None
    value, why = sizes.envelope_width(ctx.X[a[0].points], ctx.X[b[0].points], a[0].fit.params["normal"], method)
    fa, fb = a[0].fit, b[0].fit
    u = float(np.sqrt(fa.u["location"] ** 2 + fb.u["location"] ** 2 + fa.sigma**2 + fb.sigma**2))
    return method, value, u, why


def _two_point_widths(dim, ctx: Context) -> tuple[float, float] | None:
    """The (min, max) two-point widths between a distance's two measured planes, or None."""
    sets = dim.faces if len(dim.faces) == 2 else (dim.faces[0][:1], dim.faces[0][1:])
    a, b = ctx.features_of(sets[0]), ctx.features_of(sets[1])
    if not a or not b or a[0].fit is None or b[0].fit is None or not len(a[0].points) or not len(b[0].points):
        return None
    w = sizes.two_point_widths(ctx.X[a[0].points], ctx.X[b[0].points], a[0].fit.params["normal"])
    return (float(w.min()), float(w.max())) if len(w) else None


def _distance(dim, ctx: Context):
    sets = dim.faces if len(dim.faces) == 2 else (dim.faces[0][:1], dim.faces[0][1:])
    a, b = ctx.features_of(sets[0]), ctx.features_of(sets[1])
    if not a or not b or a[0].kind != "plane" or b[0].kind != "plane" or a[0].fit is None or b[0].fit is None:
        return None, None, "distances are measured between two measured planes only"
    fa, fb = a[0].fit, b[0].fit
    value = abs(float((fb.params["point"] - fa.params["point"]) @ fa.params["normal"]))
    return value, float(np.hypot(fa.u["location"], fb.u["location"])), ""


def _direction(f):
    """(unit direction, its angular uncertainty in radians, "normal" or "axis") of a measured plane, cylinder
    or cone; None when the feature has neither."""
    p = f.fit.params if f.fit is not None else {}
    if f.kind == "plane" and "normal" in p:
        return np.asarray(p["normal"], float), float(f.fit.u.get("angle", 0.0)), "normal"
    if "axis_dir" in p:
        return np.asarray(p["axis_dir"], float), float(f.fit.u.get("angle", 0.0)), "axis"
    return None


def _angle(dim, ctx: Context):
    """The angle (degrees) between two measured features: planes by their normals, cylinders and cones by
    their axes, a plane and an axis as the line's angle to the plane. Which of the angle and its supplement
    the drawing means is the one nearer its nominal (the two only meet at 90 degrees, where they agree)."""
    sets = dim.faces if len(dim.faces) == 2 else (dim.faces[0][:1], dim.faces[0][1:])
    a, b = ctx.features_of(sets[0]), ctx.features_of(sets[1])
    da, db = (_direction(x[0]) if x else None for x in (a, b))
    if da is None or db is None:
        return None, None, "angles are measured between measured planes, cylinders or cones only"
    between = float(np.degrees(np.arccos(np.clip(abs(float(da[0] @ db[0])), 0.0, 1.0))))  # 0..90
    if da[2] != db[2]:  # a plane and an axis: the line's angle to the plane
        between = 90.0 - between
    value = min((between, 180.0 - between), key=lambda v: abs(v - dim.value))
    return value, float(np.degrees(np.hypot(da[1], db[1]))), ""


def main_frame(pmi) -> tuple[str, ...] | None:
    """The datum reference frame of the drawing: the fullest one, the most used among those."""
    counts: dict = {}
    for t in pmi.tolerances:
        if t.datums:
            counts[t.datums] = counts.get(t.datums, 0) + 1
    return max(counts, key=lambda d: (len(d), counts[d])) if counts else None


def _frame_record(ctx: Context, letters) -> DatumFrame | None:
    if letters is None:
        return None
    fr = ctx.frame(tuple(letters))
    if not fr.ok:
        return DatumFrame(tuple(letters), None, (), fr.why)
    return DatumFrame(tuple(letters), np.asarray(fr.value[0], dtype=np.float64), tuple(fr.value[2]), "")


def alignment_uncertainty(X: NDArray, fit_rms: float, n_fit: int) -> tuple[float, float, NDArray]:
    """The best fit's own standard uncertainty: translation sigma/sqrt(n), rotation that over the
    scan's RMS extent (a rigid fit of n points with residual sigma), about the scan's centre; with
    the fit's stopping step (uniform within it) added in quadrature."""
    from scanqc.registration.config import FIT_STOP

    c = X.mean(0)
    extent = float(np.sqrt(np.mean(np.sum((X - c) ** 2, axis=1)))) or 1.0
    stop_t = FIT_STOP[0] * float(np.linalg.norm(np.ptp(X, axis=0))) / np.sqrt(3.0)
    stop_r = np.radians(FIT_STOP[1]) / np.sqrt(3.0)
    ut = float(fit_rms) / np.sqrt(max(n_fit, 1))
    return float(np.hypot(ut, stop_t)), float(np.hypot(ut / extent, stop_r)), c


def inspect_part(
    X: NDArray,
    dev: NDArray,
    triangle: NDArray,
    mesh,
    surface,
    *,
    band: float,
    spacing: float,
    fit_rms: float,
    rule: str = "simple",
    n_fit: int = 0,
    form_filter: int = 0,
    standard: str = "iso",
    size_methods: dict | None = None,
) -> PartInspection:
    """Features, GD&T and sizes of a best-fitted scan ``X`` (CAD frame) of a B-rep part; ``n_fit``:
    the points the best fit used (for its own uncertainty)."""
    au = alignment_uncertainty(X, fit_rms, n_fit or len(X))
    margin = max(2.0 * spacing, 1e-4 * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))))
    features = measure_features(X, dev, triangle, mesh, band=band, margin=margin, form_filter=form_filter)
    pmi = mesh.brep.pmi
    notes = list(mesh.brep.notes)
    if form_filter > 1:
        notes.append(
            "form values (flatness, cylindricity, sphericity, line elements' straightness) after a low-pass over "
            f"{form_filter} neighbouring "
            "points (the scanner's noise out of the zone); least-squares sizes and locations unfiltered"
        )
    if pmi is None or pmi.empty:
        return PartInspection(tuple(features), (), (), rule, tuple(notes), alignment_u=au)
    ctx = Context(X, dev, features, mesh, surface, spacing, pmi, fit_rms, form_filter, standard, size_methods)
    gdt = tuple(judge_tolerance(t, ctx, rule) for t in pmi.tolerances)
    dims = tuple(judge_dimension(d, ctx, rule) for d in pmi.dimensions)
    gdt = tuple(sorted(gdt, key=lambda g: VERDICT_ORDER[g.verdict]))
    return PartInspection(
        tuple(features),
        gdt,
        tuple(sorted(dims, key=lambda g: VERDICT_ORDER[g.verdict])),
        rule,
        tuple(notes),
        datum_frame=_frame_record(ctx, main_frame(pmi)),
        datum_faces={a: tuple(d.faces) for a, d in pmi.datums.items() if d.faces},
        alignment_u=au,
    )
