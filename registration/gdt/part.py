"""Feature inspection of a part: its features measured, its PMI judged (see the package modules)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.gdt import datums as dat
from scanqc.registration.gdt import evaluate as ev
from scanqc.registration.gdt import features as feats
from scanqc.registration.gdt import lines

DECISION_RULES = ("simple", "iso14253")
_FORM = {"plane": "flatness", "cylinder": "cylindricity", "sphere": "sphericity", "cone": "form"}


@dataclass(frozen=True, eq=False)
class PartInspection:
    features: tuple[feats.Feature, ...]
    gdt: tuple[dict, ...]
    dimensions: tuple[dict, ...]
    decision_rule: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    datum_frame: dict | None = None  # the part's main datum reference frame: datums, T (scan onto datums) or reason
    datum_faces: dict = field(default_factory=dict)  # letter -> B-rep faces of its datum feature
    alignment_u: tuple | None = None  # (translation u, rotation u in rad, centre): the best fit's own uncertainty

    def datum_points(self) -> dict:
        """Letter -> indices of the scan points on its datum feature."""
        by_face = {fc: f for f in self.features for fc in f.faces}
        out = {}
        for letter, faces in self.datum_faces.items():
            fs = {by_face[fc].id: by_face[fc] for fc in faces if fc in by_face}
            out[letter] = np.concatenate([f.points for f in fs.values()]) if fs else np.zeros(0, np.int64)
        return out

    def to_dict(self) -> dict:
        return {
            "features": [feature_dict(f, self.alignment_u) for f in self.features],
            "gdt": list(self.gdt),
            "dimensions": list(self.dimensions),
            "decision_rule": self.decision_rule,
            "notes": list(self.notes),
            "datum_frame": self.datum_frame,
        }


def _j(v):
    if isinstance(v, np.ndarray):
        return [float(x) for x in v]
    return float(v) if isinstance(v, (float, np.floating)) else v


def _public(kind: str, p: dict) -> dict:
    keys = {
        "plane": ("point", "normal"),
        "cylinder": ("axis_point", "axis_dir", "diameter"),
        "sphere": ("center", "diameter"),
        "cone": ("apex", "axis_dir", "half_angle"),
    }.get(kind, ())
    out = {k: _j(p[k]) for k in keys if k in p}
    if "half_angle" in out:
        out["half_angle"] = float(np.degrees(out["half_angle"]))  # degrees, as drawings give it
    return out


def _located_at(f: feats.Feature):
    p = f.fit.params
    return p.get("axis_point", p.get("point", p.get("center", p.get("apex"))))


def feature_dict(f: feats.Feature, alignment_u: tuple | None = None) -> dict:
    """The feature as the JSON gives it; a location's uncertainty includes the best fit's own
    (``alignment_u``: its translation and rotation uncertainties and the centre they refer to)."""
    d = {
        "id": f.id,
        "type": f.kind,
        "faces": list(f.faces),
        "n_points": int(len(f.points)),
        "nominal": _public(f.kind, f.nominal),
        "measured": None,
        "deviation": None,
        "uncertainty": None,
        "reason": f.reason,
    }
    if f.fit is None:
        return d
    m = _public(f.kind, f.fit.params)
    if f.form is not None:
        m[_FORM.get(f.kind, "form")] = float(f.form)
    d["measured"] = m
    d["deviation"] = deviation(f)
    u = {k: float(v) for k, v in f.fit.u.items()} | ({"form": float(f.form_u)} if f.form_u is not None else {})
    if alignment_u is not None and "location" in u:
        ut, ur, c = alignment_u
        u["alignment"] = float(np.hypot(ut, ur * np.linalg.norm(np.asarray(_located_at(f)) - c)))
        u["location"] = float(np.hypot(u["location"], u["alignment"]))
    d["uncertainty"] = u
    return d


def deviation(f: feats.Feature) -> dict:
    """Size, location and orientation of the measured feature against its nominal."""
    n, m = f.nominal, f.fit.params
    out: dict = {}
    if "diameter" in n and "diameter" in m:
        out["size"] = float(m["diameter"] - n["diameter"])
    if f.kind == "plane":
        out["location"] = float((m["point"] - n["point"]) @ n["normal"])
        out["angle_deg"] = float(np.degrees(np.arccos(np.clip(abs(m["normal"] @ n["normal"]), -1, 1))))
    elif f.kind == "cylinder":
        out["location"] = float(feats.fits.axis_distance(m["axis_point"][None], n["axis_point"], n["axis_dir"])[0])
        out["angle_deg"] = float(np.degrees(np.arccos(np.clip(abs(m["axis_dir"] @ n["axis_dir"]), -1, 1))))
    elif f.kind == "sphere":
        out["location"] = float(np.linalg.norm(m["center"] - n["center"]))
    elif f.kind == "cone":
        out["location"] = float(np.linalg.norm(m["apex"] - n["apex"]))
        out["half_angle_deg"] = float(np.degrees(m["half_angle"] - n["half_angle"]))
    return out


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


class _Context:
    """What every PMI item needs: the features by face, the scan, the datum frames (cached)."""

    def __init__(self, X, dev, features, mesh, surface, spacing, pmi, fit_u, form_filter: int = 0):
        self.X, self.dev, self.features, self.mesh, self.surface, self.pmi = X, dev, features, mesh, surface, pmi
        self.form_filter = int(form_filter)  # the low-pass before form zones (straightness's line elements too)
        self.fit_u = float(fit_u)  # the best fit's residual RMS: the uncertainty of a best-fit profile
        self.by_face = {fc: f for f in features for fc in f.faces}
        self.spacing = spacing
        self._frames: dict = {}

    def features_of(self, faces) -> list:
        seen, out = set(), []
        for fc in faces:
            f = self.by_face.get(fc)
            if f is not None and f.id not in seen:
                seen.add(f.id)
                out.append(f)
        return out

    def points(self, fs) -> NDArray:
        return np.concatenate([f.points for f in fs]) if fs else np.zeros(0, np.int64)

    def datum(self, letter: str):
        """(nominal geom, measured geom, u) of one datum, or a reason string."""
        d = self.pmi.datums.get(letter)
        if d is None:
            return f"datum {letter} is not defined in the file"
        if not d.faces and d.targets:
            return self._targets(letter, np.array(d.targets, float))
        fs = self.features_of(d.faces)
        if not fs:
            return f"datum {letter}: its datum feature is not linked to B-rep faces in the file"
        f = fs[0]
        if f.kind == "plane" and len(fs) == 2 and fs[1].kind == "plane":
            return self._center_plane(letter, fs)
        nom = dat.nominal_geom(f.kind, f.nominal)
        P = self.X[self.points(fs)]
        if nom is None or len(P) < feats.MIN_POINTS.get(f.kind, 10):
            return (
                f"datum {letter}: "
                f"{'too few scan points on its feature' if nom else f'a {f.kind} cannot be a datum here'}"
            )
        meas, u = dat.simulate(f.kind, P, f.nominal)
        return nom, meas, u

    def _targets(self, letter, T):
        """A datum set up by point targets (datums.target_datum): on faces that face one way (within 10
        degrees), or on two opposed ones (the datum then the plane centred between them)."""
        N = self.surface.outward_normals(T)
        same, opposed = N @ N[0] > np.cos(np.radians(10.0)), N @ N[0] < -np.cos(np.radians(10.0))
        offsets = None
        if not same.all():
            if not (same | opposed).all():
                return f"datum {letter}: its {len(T)} point targets lie on faces that face more than two ways"
            n = N[same].mean(0) - N[opposed].mean(0)
            n /= np.linalg.norm(n)
            mid = (T[same].mean(0) + T[opposed].mean(0)) / 2
            offsets = -np.outer((T - mid) @ n, n)  # each target onto the centre plane
            N = np.array([n])
        nom, meas, u = dat.target_datum(T, N.mean(0), self.X, max(6 * self.spacing, 5e-3 * self._size()), offsets)
        return (nom, meas, u) if meas is not None else f"datum {letter}: too few scan points at its targets"

    def _center_plane(self, letter, fs):
        a, b = fs
        if a.fit is None or b.fit is None:
            return f"datum {letter}: too few scan points on its feature"
        na, nb = a.nominal["normal"], b.nominal["normal"]
        if na @ nb > -1 + 1e-9:
            return f"datum {letter}: two planes that are not opposed cannot be a datum here"
        mid = lambda p, q: (np.asarray(p) + np.asarray(q)) / 2  # noqa: E731
        nom = dat.DatumGeom("plane", mid(a.nominal["point"], b.nominal["point"]), na)
        ma, mb = a.fit.params, b.fit.params
        n = ma["normal"] - mb["normal"]
        meas = dat.DatumGeom("plane", mid(ma["point"], mb["point"]), n / np.linalg.norm(n))
        return nom, meas, float(np.hypot(a.fit.u["location"], b.fit.u["location"]) / 2)

    def _size(self) -> float:
        return float(np.linalg.norm(np.ptp(self.mesh.vertices, axis=0)))

    def frame(self, letters: tuple[str, ...]):
        """(T moving the scan onto the datums, u of the datums, free dofs) or a reason string."""
        if letters in self._frames:
            return self._frames[letters]
        got = [self.datum(a) for a in letters]
        bad = next((g for g in got if isinstance(g, str)), None)
        if bad is not None:
            self._frames[letters] = bad
            return bad
        Rn, on, free = dat.frame([g[0] for g in got])
        Rm, om, _ = dat.frame([g[1] for g in got], fallback=(Rn, on))
        T = dat.align_transform((Rn, on), (Rm, om))
        res = (T, float(np.sqrt(sum(g[2] ** 2 for g in got))), free, got)
        self._frames[letters] = res
        return res


def judge_tolerance(tol, ctx: _Context, rule: str) -> dict:
    out = {
        "name": tol.name,
        "kind": tol.kind,
        "tolerance": tol.tolerance,
        "datums": list(tol.datums),
        "faces": list(tol.faces),
        "features": [],
        "measured": None,
        "uncertainty": None,
        "verdict": "not evaluated",
        "reason": "",
    }
    fs = ctx.features_of(tol.faces)
    out["features"] = [f.id for f in fs]
    try:
        value, u, note = _evaluate(tol, fs, ctx)
    except (np.linalg.LinAlgError, ValueError) as e:
        value, u, note = None, None, f"could not be evaluated ({e})"
    if value is None:
        out["reason"] = note
        return out
    limit = tol.tolerance
    if tol.material:
        hole = any(not ctx.mesh.brep.face(fc).outward for f in fs for fc in f.faces if f.kind == "cylinder")
        b, why = ev.bonus(tol, fs[0], ctx.pmi.dimensions, hole)
        limit += b
        note = "; ".join(x for x in (note, why) if x)
    out.update(
        measured=float(value),
        uncertainty=float(u),
        tolerance_applied=float(limit),
        verdict=ev.decide(value, u, limit, rule=rule),
        reason=note,
    )
    return out


def _evaluate(tol, fs, ctx: _Context):
    """(value, standard uncertainty, note) of one tolerance over its features, or (None, None, why)."""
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
    if isinstance(fr, str):
        return None, None, fr
    T, u_datum, free, got = fr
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


def judge_dimension(dim, ctx: _Context, rule: str) -> dict:
    out = {
        "name": dim.name,
        "kind": dim.kind,
        "nominal": dim.value,
        "lower": dim.lower,
        "upper": dim.upper,
        "faces": [list(s) for s in dim.faces],
        "features": [],
        "measured": None,
        "uncertainty": None,
        "verdict": "not evaluated",
        "reason": "",
    }
    if dim.lower is None:
        out["reason"] = "no plus/minus tolerance in the file"
        return out
    fs = ctx.features_of(dim.faces[0]) if dim.faces else []
    out["features"] = list(dict.fromkeys(f.id for faces in dim.faces for f in ctx.features_of(faces)))
    if dim.kind in ("diameter", "radius") and fs and fs[0].fit is not None and "diameter" in fs[0].fit.params:
        f = fs[0]
        k = 1.0 if dim.kind == "diameter" else 0.5
        value, u = k * float(f.fit.params["diameter"]), k * float(f.fit.u["diameter"])
    elif dim.kind in ("thickness", "distance", "angle_between") and (len(dim.faces) == 2 or len(fs) >= 2):
        value, u, why = (_angle if dim.kind == "angle_between" else _distance)(dim, ctx)
        if value is None:
            out["reason"] = why
            return out
    else:
        out["reason"] = (
            f"{dim.kind} dimensions are not measured yet"
            if dim.kind not in ("diameter", "radius")
            else f"{fs[0].id}: {fs[0].reason}"
            if fs and fs[0].reason
            else "its feature has no measured size"
        )
        return out
    lo, hi = dim.value - dim.lower, dim.value + dim.upper
    out.update(measured=value, uncertainty=u, verdict=ev.decide(value, u, hi, lo, rule=rule))
    return out


def _distance(dim, ctx: _Context):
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


def _angle(dim, ctx: _Context):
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


def _frame_record(ctx: _Context, letters) -> dict | None:
    if letters is None:
        return None
    fr = ctx.frame(tuple(letters))
    if isinstance(fr, str):
        return {"datums": list(letters), "T": None, "free": [], "reason": fr}
    return {"datums": list(letters), "T": fr[0].tolist(), "free": list(fr[2]), "reason": ""}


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
    ctx = _Context(X, dev, features, mesh, surface, spacing, pmi, fit_rms, form_filter)
    gdt = tuple(judge_tolerance(t, ctx, rule) for t in pmi.tolerances)
    dims = tuple(judge_dimension(d, ctx, rule) for d in pmi.dimensions)
    order = {"fail": 0, "not proven": 1, "not evaluated": 2, "pass": 3}
    gdt = tuple(sorted(gdt, key=lambda g: order[g["verdict"]]))
    return PartInspection(
        tuple(features),
        gdt,
        tuple(sorted(dims, key=lambda g: order[g["verdict"]])),
        rule,
        tuple(notes),
        datum_frame=_frame_record(ctx, main_frame(pmi)),
        datum_faces={a: tuple(d.faces) for a, d in pmi.datums.items() if d.faces},
        alignment_u=au,
    )
