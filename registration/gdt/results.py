"""What a part inspection found, as frozen data with its JSON form: each feature's fit, each GD&T
characteristic and toleranced size with its verdict (or why it was not evaluated), the main datum frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import Problem
from scanqc.registration.gdt import features as feats

_FORM = {"plane": "flatness", "cylinder": "cylindricity", "sphere": "sphericity", "cone": "form"}
Verdict = (
    str  # "pass", "fail", "not proven" (ISO 14253: inside the limits by less than the uncertainty), "not evaluated"
)
VERDICT_ORDER = {"fail": 0, "not proven": 1, "not evaluated": 2, "pass": 3}


@dataclass(frozen=True)
class Characteristic:
    """One GD&T tolerance of the drawing judged on the scan: ``measured`` with its standard ``uncertainty``
    against ``tolerance_applied`` (the tolerance plus any material-condition bonus); ``reason`` says how, or
    why it was not evaluated."""

    name: str
    kind: str
    tolerance: float
    datums: tuple[str, ...]
    faces: tuple[int, ...]
    features: tuple[str, ...] = ()
    measured: float | None = None
    uncertainty: float | None = None
    verdict: Verdict = "not evaluated"
    reason: str = ""
    tolerance_applied: float | None = None
    zone_diameter: bool = False  # the frame's value is a diameter (a cylindrical zone)
    material: str = ""  # "M" (maximum), "L" (least material condition) or "" (regardless of feature size)
    modifiers: tuple[str, ...] = ()  # the frame's other modifiers as read (all_around, ...)
    method: str = ""  # how ``measured`` was had (a minimum zone, a zone about the simulated datums, ...)
    supplemental: tuple[str, ...] = ()  # placed on supplemental curves, no face: their kinds (line, circle, ...)

    @property
    def problem(self) -> Problem | None:
        return Problem("not_evaluated", self.reason) if self.verdict == "not evaluated" else None

    def to_dict(self) -> dict:
        out = {
            "name": self.name,
            "kind": self.kind,
            "tolerance": self.tolerance,
            "datums": list(self.datums),
            "faces": list(self.faces),
            "features": list(self.features),
            "measured": self.measured,
            "uncertainty": self.uncertainty,
            "verdict": self.verdict,
            "reason": self.reason,
            "method": self.method,
            "zone_diameter": self.zone_diameter,
            "material": self.material,
            "modifiers": list(self.modifiers),
            "supplemental": list(self.supplemental),
        }
        if self.tolerance_applied is not None:
            out["tolerance_applied"] = self.tolerance_applied
        return out


@dataclass(frozen=True)
class SizeCheck:
    """One toleranced size of the drawing (a diameter, a distance, an angle) measured on the scan, against
    its limits ``nominal - lower`` and ``nominal + upper``."""

    name: str
    kind: str
    nominal: float
    lower: float | None
    upper: float | None
    faces: tuple[tuple[int, ...], ...]
    features: tuple[str, ...] = ()
    measured: float | None = None
    uncertainty: float | None = None
    verdict: Verdict = "not evaluated"
    reason: str = ""
    method: str = ""  # what gave ``measured``: least-squares, max-inscribed, min-circumscribed, two-point
    local: tuple[float, float] | None = None  # the two-point local sizes' (min, max), where they were taken

    @property
    def problem(self) -> Problem | None:
        return Problem("not_evaluated", self.reason) if self.verdict == "not evaluated" else None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "method": self.method,
            "local": None if self.local is None else list(self.local),
            "nominal": self.nominal,
            "lower": self.lower,
            "upper": self.upper,
            "faces": [list(s) for s in self.faces],
            "features": list(self.features),
            "measured": self.measured,
            "uncertainty": self.uncertainty,
            "verdict": self.verdict,
            "reason": self.reason,
        }


@dataclass(frozen=True, eq=False)
class DatumFrame:
    """The part's main datum reference frame: its letters, the transform that moves the scan onto the
    simulated datums (None when they cannot be set up, ``reason`` then says why) and the free motions."""

    datums: tuple[str, ...]
    T: NDArray | None
    free: tuple[str, ...] = ()
    reason: str = ""

    def to_dict(self) -> dict:
        return {
            "datums": list(self.datums),
            "T": None if self.T is None else np.asarray(self.T).tolist(),
            "free": list(self.free),
            "reason": self.reason,
        }


@dataclass(frozen=True, eq=False)
class PartInspection:
    features: tuple[feats.Feature, ...]
    gdt: tuple[Characteristic, ...]
    dimensions: tuple[SizeCheck, ...]
    decision_rule: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    datum_frame: DatumFrame | None = None  # the part's main datum reference frame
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
            "gdt": [g.to_dict() for g in self.gdt],
            "dimensions": [d.to_dict() for d in self.dimensions],
            "decision_rule": self.decision_rule,
            "part_notes": list(self.notes),  # how the features were measured ("notes" are the inspection's, coded)
            "datum_frame": None if self.datum_frame is None else self.datum_frame.to_dict(),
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
        "internal": f.nominal.get("internal"),  # a cylinder's material outside it (a hole), or None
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
