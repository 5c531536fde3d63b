"""Tolerances placed on supplemental geometry, read from a STEP AP242 file's Part 21 text.

A drawing may tolerance an element that is no face of the part: a line element of a surface (NIST CTC-05's
straightness), a profile along a section. AP242 writes it as a curve in a ``CONSTRUCTIVE_GEOMETRY_REPRESENTATION``
that a ``GEOMETRIC_ITEM_SPECIFIC_USAGE`` links to the tolerance's ``SHAPE_ASPECT`` (CAx-IF recommended practices
for supplemental geometry). OpenCascade's GD&T reader drops such a tolerance or leaves it without faces; here each
one is read with its kind, value, datums and its curves sampled as polylines (file units), so that it can be
judged on the scan's points along the curve (:mod:`scanqc.registration.gdt.elements`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from scanqc.registration.cad import part21
from scanqc.registration.cad.part21 import MM_PER, NUM, Entity, aspect_items, numbers

_HEAD = re.compile(r"([A-Z_]*TOLERANCE)\(\s*(?:''|\$)\s*,\s*(?:''|\$)\s*,\s*#(\d+)\s*,\s*#(\d+)")
_KINDS = {
    "STRAIGHTNESS_TOLERANCE": "straightness",
    "FLATNESS_TOLERANCE": "flatness",
    "ROUNDNESS_TOLERANCE": "circularity",
    "CYLINDRICITY_TOLERANCE": "cylindricity",
    "LINE_PROFILE_TOLERANCE": "profile_of_line",
    "SURFACE_PROFILE_TOLERANCE": "profile_of_surface",
    "PARALLELISM_TOLERANCE": "parallelism",
    "PERPENDICULARITY_TOLERANCE": "perpendicularity",
    "ANGULARITY_TOLERANCE": "angularity",
    "POSITION_TOLERANCE": "position",
    "CONCENTRICITY_TOLERANCE": "concentricity",
    "COAXIALITY_TOLERANCE": "coaxiality",
    "SYMMETRY_TOLERANCE": "symmetry",
    "CIRCULAR_RUNOUT_TOLERANCE": "circular_runout",
    "TOTAL_RUNOUT_TOLERANCE": "total_runout",
}
CURVES = ("TRIMMED_CURVE", "LINE", "CIRCLE", "POLYLINE", "B_SPLINE_CURVE_WITH_KNOTS", "COMPOSITE_CURVE", "EDGE_CURVE")
SAMPLES = 200  # points a curve is sampled at (a line needs two; arcs and splines are followed closely)


@dataclass(frozen=True)
class CurveElement:
    """One toleranced curve: ``points`` along it (file units), ``kind`` its basis (line, circle, polyline,
    b_spline), ``bounded`` False for a bare LINE (two points on it; it runs as far as the part does)."""

    kind: str
    name: str
    points: tuple[tuple[float, float, float], ...]
    bounded: bool = True


@dataclass(frozen=True)
class OnSupplemental:
    """A tolerance whose toleranced feature is supplemental geometry: ``elements`` its curves; ``unread`` the
    entity types of items that could not be sampled (then said, not guessed)."""

    kind: str
    value: float
    datums: tuple[str, ...]
    material: str
    elements: tuple[CurveElement, ...]
    unread: tuple[str, ...] = ()


def _point(ents: dict[int, Entity], r: int) -> np.ndarray | None:
    e = ents.get(r)
    if e is None or e.type != "CARTESIAN_POINT":
        return None
    v = numbers(e)
    return np.array(v[:3] + [0.0] * (3 - len(v[:3])))


def _direction(ents: dict[int, Entity], r: int) -> np.ndarray | None:
    e = ents.get(r)
    if e is not None and e.type == "VECTOR" and e.refs:
        d = _direction(ents, e.refs[0])
        mag = numbers(e)
        return None if d is None else d * (mag[-1] if mag else 1.0)
    if e is None or e.type != "DIRECTION":
        return None
    v = np.array((numbers(e) + [0.0, 0.0, 0.0])[:3])
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else None


def _args(body: str) -> list[str]:
    """The top-level arguments of an entity's (strings already blanked) parameter list."""
    inner = body[body.find("(") + 1 : body.rfind(")")]
    out, depth, cur = [], 0, []
    for ch in inner:
        if ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        depth += (ch == "(") - (ch == ")")
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _trim(ents, text: str, basis: str) -> tuple[np.ndarray | None, float | None]:
    """A trim select: its point (CARTESIAN) and its parameter value, each None when the file gives none."""
    pts = [_point(ents, int(r)) for r in re.findall(r"#(\d+)", text)]
    par = re.search(r"PARAMETER_VALUE\(\s*(" + NUM + r")\s*\)", text)
    return next((p for p in pts if p is not None), None), float(par.group(1)) if par else None


def _line(ents, e: Entity):
    a = _args(e.body)
    p, v = _point(ents, int(a[1][1:])), _direction(ents, int(a[2][1:]))
    if p is None or v is None:
        return None
    u = v / np.linalg.norm(v)
    return "line", (lambda t: p + np.outer(t, v)), (lambda q: float((q - p) @ u) / float(np.linalg.norm(v))), None


def _circle(ents, e: Entity, angle: float):
    a = _args(e.body)
    ax = ents.get(int(a[1][1:]))
    radius = float(a[2])
    if ax is None or ax.type != "AXIS2_PLACEMENT_3D" or not ax.refs:
        return None
    c = _point(ents, ax.refs[0])
    z = _direction(ents, ax.refs[1]) if len(ax.refs) > 1 else np.array([0.0, 0.0, 1.0])
    x = _direction(ents, ax.refs[2]) if len(ax.refs) > 2 else None
    if c is None or z is None:
        return None
    x = np.cross([0.0, 1.0, 0.0] if abs(z[0]) > 0.9 else [1.0, 0.0, 0.0], z) if x is None else x - (x @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)

    def at(t):
        th = np.asarray(t, float) * angle
        return c + radius * (np.outer(np.cos(th), x) + np.outer(np.sin(th), y))

    return "circle", at, (lambda q: float(np.arctan2((q - c) @ y, (q - c) @ x)) / angle), (0.0, 2 * np.pi / angle)


def _bspline(ents, e: Entity):
    from scipy.interpolate import BSpline

    a = _args(e.body)
    degree = int(float(a[1]))
    cps = [_point(ents, int(r)) for r in re.findall(r"#(\d+)", a[2])]
    mults = [int(float(v)) for v in re.findall(NUM, a[6])]
    knots = [float(v) for v in re.findall(NUM, a[7])]
    if any(p is None for p in cps) or len(mults) != len(knots) or not cps:
        return None
    t = np.repeat(knots, mults)
    if len(t) != len(cps) + degree + 1:
        return None
    curve = BSpline(t, np.array(cps), degree)
    ts = np.linspace(t[degree], t[-degree - 1], 4 * SAMPLES)
    dense = curve(ts)

    def param(q):
        return float(ts[int(np.argmin(np.linalg.norm(dense - q, axis=1)))])

    return "b_spline", (lambda s: curve(np.asarray(s, float))), param, (float(t[degree]), float(t[-degree - 1]))


def _basis(ents, r: int, angle: float):
    e = ents.get(r)
    if e is None:
        return None
    if e.type == "LINE":
        return _line(ents, e)
    if e.type == "CIRCLE":
        return _circle(ents, e, angle)
    if e.type == "B_SPLINE_CURVE_WITH_KNOTS":
        return _bspline(ents, e)
    return None


def _between(basis, p0, t0, p1, t1, forward: bool, cartesian: bool) -> np.ndarray:
    kind, at, param, period = basis
    s0 = param(p0) if p0 is not None and (cartesian or t0 is None) else t0
    s1 = param(p1) if p1 is not None and (cartesian or t1 is None) else t1
    if kind == "circle" and period is not None:
        span = period[1]
        s1 = s0 + ((s1 - s0) % span if forward else -((s0 - s1) % span))
    n = 2 if kind == "line" else SAMPLES
    return at(np.linspace(s0, s1, n))


def _trimmed(ents, e: Entity, angle: float):
    a = _args(e.body)
    basis = _basis(ents, int(a[1][1:]), angle)
    if basis is None:
        return None
    (p0, t0), (p1, t1) = _trim(ents, a[2], basis[0]), _trim(ents, a[3], basis[0])
    if (p0 is None and t0 is None) or (p1 is None and t1 is None):
        return None
    pts = _between(basis, p0, t0, p1, t1, ".T." in a[4], ".CARTESIAN." in a[5] if len(a) > 5 else True)
    return basis[0], pts, True


def sample_curve(ents: dict[int, Entity], r: int, angle: float = 1.0, depth: int = 0):
    """(kind, (M, 3) points along the curve, bounded) of a curve entity, or None when it cannot be sampled.
    ``angle``: radians per unit of the file's plane angle (a circle's trim parameters)."""
    e = ents.get(r)
    if e is None or depth > 8:
        return None
    if e.type == "TRIMMED_CURVE":
        return _trimmed(ents, e, angle)
    if e.type == "POLYLINE":
        pts = [_point(ents, q) for q in e.refs]
        return None if len(pts) < 2 or any(p is None for p in pts) else ("polyline", np.array(pts), True)
    if e.type == "EDGE_CURVE" and len(e.refs) >= 3:
        v0, v1 = (ents.get(q) for q in e.refs[:2])
        ends = [_point(ents, v.refs[0]) if v is not None and v.refs else None for v in (v0, v1)]
        basis = _basis(ents, e.refs[2], angle)
        if basis is None or ends[0] is None or ends[1] is None:
            return None
        return basis[0], _between(basis, ends[0], None, ends[1], None, ".T." in e.body.rsplit(",", 1)[-1], True), True
    if e.type == "COMPOSITE_CURVE":
        parts = [sample_curve(ents, s.refs[-1], angle, depth + 1) for s in map(ents.get, e.refs) if s and s.refs]
        if not parts or any(p is None for p in parts):
            return None
        return "composite", np.concatenate([p[1] for p in parts]), True
    basis = _basis(ents, r, angle)
    if basis is None:
        return None
    if basis[3] is not None:  # a whole circle or spline
        return basis[0], basis[1](np.linspace(*basis[3], SAMPLES)), True
    return basis[0], basis[1](np.array([0.0, 1.0])), False


def angle_unit(ents: dict[int, Entity]) -> float:
    """Radians per unit of the file's plane angles: a degree when the file declares its angles in degrees."""
    for e in ents.values():
        if "PLANE_ANGLE_UNIT" in e.body and "CONVERSION_BASED_UNIT" in e.body:
            if any("deg" in s.lower() for s in e.strings):
                return float(np.pi / 180.0)
    return 1.0


def _letters(ents: dict[int, Entity], r: int, depth: int = 0) -> list[str]:
    """Datum letters under a datum system, reference or compartment, in the order the file lists them."""
    e = ents.get(r)
    if e is None or depth > 4 or e.type == "PRODUCT_DEFINITION_SHAPE":
        return []
    if e.type == "DATUM":
        return [e.strings[-1]] if e.strings else []
    out: list[str] = []
    for q in e.refs:
        out += [x for x in _letters(ents, q, depth + 1) if x not in out]
    return out


def _curves(ents: dict[int, Entity], items: list[int], angle: float) -> tuple[list[CurveElement], list[str]]:
    got, unread = [], []
    for r in items:
        e = ents[r]
        if e.type in ("GEOMETRIC_CURVE_SET", "GEOMETRIC_SET"):
            more, bad = _curves(ents, [q for q in e.refs if q in ents], angle)
            got, unread = got + more, unread + bad
            continue
        s = sample_curve(ents, r, angle) if e.type in CURVES else None
        if s is None:
            unread.append(e.type)
        else:
            got.append(CurveElement(s[0], e.strings[0] if e.strings else "", tuple(map(tuple, s[1].tolist())), s[2]))
    return got, unread


def _magnitude(ents: dict[int, Entity], r: int, unit: str) -> float | None:
    """A tolerance's value in the file's length unit ``unit``: its LENGTH_MEASURE, converted where its own unit
    is another (a drawing in inches may say a tolerance in mm)."""
    e = ents.get(r)
    got = re.search(r"LENGTH_MEASURE\(\s*(" + NUM + r")\s*\)", e.body) if e is not None else None
    if got is None:
        return None
    own = next((part21.unit_name(ents[q]) for q in e.refs if q in ents and "LENGTH_UNIT" in ents[q].body), None)
    k = MM_PER.get(own or unit, 1.0) / MM_PER.get(unit, 1.0)
    return float(got.group(1)) * k


def on_supplemental(ents: dict[int, Entity]) -> list[OnSupplemental]:
    """Every geometric tolerance whose toleranced shape aspect names supplemental geometry and no face."""
    angle, unit = angle_unit(ents), part21.length_unit(ents)
    out = []
    for e in ents.values():
        m = _HEAD.search(e.body)
        kind = next((v for k, v in _KINDS.items() if k + "(" in e.body), None)
        if m is None or kind is None:
            continue
        items = [r for r in aspect_items(ents, int(m.group(3))) if r in ents]
        if not items or any(ents[r].type in ("ADVANCED_FACE", "FACE_SURFACE") for r in items):
            continue
        value = _magnitude(ents, int(m.group(2)), unit)
        if value is None:
            continue
        elements, unread = _curves(ents, items, angle)
        datums = [x for q in e.refs if q not in (int(m.group(2)), int(m.group(3))) for x in _letters(ents, q)]
        material = (
            "M"
            if ".MAXIMUM_MATERIAL_REQUIREMENT." in e.body
            else ("L" if ".LEAST_MATERIAL_REQUIREMENT." in e.body else "")
        )
        out.append(
            OnSupplemental(kind, float(value), tuple(dict.fromkeys(datums)), material, tuple(elements), tuple(unread))
        )
    return out
