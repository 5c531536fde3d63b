"""Datum targets that are areas or lines (ASME Y14.5 / ISO 5459), read from a STEP AP242 file's Part 21
text: each ``PLACED_DATUM_TARGET_FEATURE`` of kind circle, rectangle or line, its placement (the
``AXIS2_PLACEMENT_3D`` of its ``SHAPE_REPRESENTATION_WITH_PARAMETERS``: centre, normal, x direction) and its
sizes (the ``target diameter``, ``target length``, ``target width`` measures). The datum is then simulated on
the scan's points inside the area (:mod:`scanqc.registration.gdt.context`), not on the whole face."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from scanqc.registration.cad.part21 import NUM, Entity, numbers

AREA_KINDS = ("circle", "rectangle", "line")


@dataclass(frozen=True)
class TargetArea:
    """One area or line target: ``kind`` circle (``diameter``), rectangle (``length`` along ``xdir`` by
    ``width`` across it) or line (``length`` along ``xdir``), centred at ``center`` on the face whose normal is
    ``normal``; file units."""

    kind: str
    center: tuple[float, float, float]
    normal: tuple[float, float, float]
    xdir: tuple[float, float, float]
    diameter: float | None = None
    length: float | None = None
    width: float | None = None

    def contains(self, P: np.ndarray, band: float) -> np.ndarray:
        """Which points lie on the target: within ``band`` of its plane and inside its outline (a line's: within
        ``band`` of it)."""
        n = np.asarray(self.normal, float)
        x = np.asarray(self.xdir, float)
        y = np.cross(n, x)
        w = np.asarray(P, float) - self.center
        u, v, h = w @ x, w @ y, w @ n
        near = np.abs(h) <= band
        if self.kind == "circle":
            return near & (u * u + v * v <= (0.5 * (self.diameter or 0.0)) ** 2)
        if self.kind == "rectangle":
            return near & (np.abs(u) <= 0.5 * (self.length or 0.0)) & (np.abs(v) <= 0.5 * (self.width or 0.0))
        return near & (np.abs(u) <= 0.5 * (self.length or 0.0)) & (np.abs(v) <= band)


def _placement(ents: dict[int, Entity], axis: Entity):
    point, normal, xdir = (ents.get(r) for r in axis.refs[:3])
    c = np.array(numbers(point)[:3])
    n = np.array(numbers(normal)[:3]) if normal is not None else np.array([0.0, 0.0, 1.0])
    x = np.array(numbers(xdir)[:3]) if xdir is not None else np.array([1.0, 0.0, 0.0])
    n = n / np.linalg.norm(n)
    x = x - (x @ n) * n
    x = (
        x / np.linalg.norm(x)
        if np.linalg.norm(x) > 1e-12
        else np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    )
    return tuple(c.tolist()), tuple(n.tolist()), tuple((x / np.linalg.norm(x)).tolist())


def _area(ents: dict[int, Entity], tid: int, kind: str) -> TargetArea | None:
    pds = [i for i, e in ents.items() if e.type == "PROPERTY_DEFINITION" and e.refs[-1:] == (tid,)]
    reps = [
        ents.get(e.refs[1])
        for e in ents.values()
        if e.type == "SHAPE_DEFINITION_REPRESENTATION" and e.refs[:1] and e.refs[0] in pds and len(e.refs) > 1
    ]
    for rep in reps:
        if rep is None or "SHAPE_REPRESENTATION_WITH_PARAMETERS" not in rep.body:
            continue
        items = [ents.get(r) for r in rep.refs[:-1]]
        axis = next((e for e in items if e is not None and e.type == "AXIS2_PLACEMENT_3D"), None)
        if axis is None:
            continue
        sizes = {}
        for e in items:
            if e is not None and e.strings and "MEASURE" in e.body:
                sizes[e.strings[-1].replace("target ", "")] = abs(_numbers_in(e.body))
        center, normal, xdir = _placement(ents, axis)
        return TargetArea(kind, center, normal, xdir, sizes.get("diameter"), sizes.get("length"), sizes.get("width"))
    return None


def _numbers_in(body: str) -> float:
    m = re.search(r"(?:LENGTH_MEASURE|POSITIVE_LENGTH_MEASURE)\((" + NUM + r")\)", body)
    return float(m.group(1)) if m else 0.0


def target_areas(ents: dict[int, Entity]) -> dict[str, list[TargetArea]]:
    """Datum letter -> its area and line targets (point targets are :func:`.part21.datum_targets`')."""
    letters = {eid: e.strings[-1] for eid, e in ents.items() if e.type == "DATUM" and e.strings}
    out: dict[str, list[TargetArea]] = {}
    for e in ents.values():
        if e.type == "SHAPE_ASPECT_RELATIONSHIP" and len(e.refs) >= 2 and e.refs[1] in letters:
            t = ents.get(e.refs[0])
            if t is None or t.type != "PLACED_DATUM_TARGET_FEATURE" or len(t.strings) < 2:
                continue
            kind = t.strings[1].lower()
            if kind in AREA_KINDS:
                area = _area(ents, e.refs[0], kind)
                if area is not None:
                    out.setdefault(letters[e.refs[1]], []).append(area)
    return out
