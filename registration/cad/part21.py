"""What OpenCascade's reader leaves out of a STEP file, read from its Part 21 text.

Two facts: the file's length unit, and the B-rep faces of each datum feature. OpenCascade links a
datum to its faces only when the file does it with a GEOMETRIC_ITEM_SPECIFIC_USAGE; many AP242
writers (the NIST test parts among them) use an ITEM_IDENTIFIED_REPRESENTATION_USAGE with a set
of faces, which it drops. Faces are named by their ADVANCED_FACE entity; :func:`face_orders` gives
those entities in the order OpenCascade numbers the faces (the shells' face lists), and the
caller checks that order against the surface kinds OpenCascade read before trusting it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_ENTITY = re.compile(r"#(\d+)\s*=\s*((?:[^;']|'(?:[^']|'')*')*);", re.S)
_STRING = re.compile(r"'(?:[^']|'')*'")
_TYPE = re.compile(r"\s*\(?\s*([A-Z][A-Z0-9_]*)")
NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"  # a Part 21 real (or integer)
MM_PER = {"mm": 1.0, "inch": 25.4, "m": 1000.0}  # millimetres per length unit
_SURFACE_KIND = {
    "PLANE": "plane",
    "CYLINDRICAL_SURFACE": "cylinder",
    "CONICAL_SURFACE": "cone",
    "SPHERICAL_SURFACE": "sphere",
    "TOROIDAL_SURFACE": "torus",
}


@dataclass(frozen=True)
class Entity:
    type: str
    refs: tuple[int, ...]
    strings: tuple[str, ...]
    body: str


def numbers(e: Entity | None) -> list[float]:
    """The numbers among an entity's arguments (after its name), in order; [] for none."""
    return [float(v) for v in re.findall(NUM, e.body.split("(", 2)[-1])] if e is not None else []


def parse(text: str) -> dict[int, Entity]:
    """Entities of the DATA section by id: type, references (in order) and string arguments."""
    start = text.find("DATA;")
    data = text[start:] if start >= 0 else text
    out: dict[int, Entity] = {}
    for m in _ENTITY.finditer(data):
        body = m.group(2)
        t = _TYPE.match(body)
        bare = _STRING.sub("''", body)
        out[int(m.group(1))] = Entity(
            type=t.group(1) if t else "",
            refs=tuple(int(r) for r in re.findall(r"#(\d+)", bare)),
            strings=tuple(s[1:-1].replace("''", "'") for s in _STRING.findall(body)),
            body=bare,
        )
    return out


def unit_name(e: Entity) -> str | None:
    b = e.body.upper()
    if "CONVERSION_BASED_UNIT" in b:
        name = next((s.lower() for s in e.strings), "")
        return "inch" if "inch" in name else ("mm" if "milli" in name else ("m" if name.startswith("met") else None))
    if "SI_UNIT" in b and ".METRE." in b:
        return "mm" if ".MILLI." in b else ("m" if "$" in b.split("SI_UNIT", 1)[1][:8] else None)
    return None


def length_unit(ents: dict[int, Entity]) -> str:
    """ "mm", "inch" or "m": the length unit of the geometry's context (GLOBAL_UNIT_ASSIGNED_CONTEXT),
    else the first length unit declared; mm when it cannot be told."""
    for e in ents.values():
        if "GLOBAL_UNIT_ASSIGNED_CONTEXT" in e.body:
            for r in e.refs:
                u = ents.get(r)
                if u is not None and "LENGTH_UNIT" in u.body and unit_name(u):
                    return unit_name(u)
    named = [unit_name(e) for e in ents.values() if "LENGTH_UNIT" in e.body]
    return next((u for u in named if u), "mm")


def face_orders(ents: dict[int, Entity]) -> list[list[int]]:
    """Candidate orders of the ADVANCED_FACE ids as OpenCascade numbers them: the shells' face
    lists, the bodies in file order, or solids before surface models (the caller keeps the one
    whose surface kinds match what OpenCascade read)."""
    solids = ("MANIFOLD_SOLID_BREP", "BREP_WITH_VOIDS")
    bodies = [eid for eid in sorted(ents) if ents[eid].type in (*solids, "SHELL_BASED_SURFACE_MODEL")]
    first = [b for b in bodies if ents[b].type in solids] + [b for b in bodies if ents[b].type not in solids]
    return [_faces_of(ents, bodies), _faces_of(ents, first)]


def _faces_of(ents: dict[int, Entity], bodies: list[int]) -> list[int]:
    seen: set[int] = set()
    order: list[int] = []
    for b in bodies:
        for shell in ents[b].refs:
            for f in ents.get(shell, Entity("", (), (), "")).refs:
                if ents.get(f) and ents[f].type in ("ADVANCED_FACE", "FACE_SURFACE") and f not in seen:
                    seen.add(f)
                    order.append(f)
    return order


def face_kinds(ents: dict[int, Entity], faces: list[int]) -> list[str]:
    kinds = []
    for f in faces:
        refs = ents[f].refs
        surf = ents.get(refs[-1]) if refs else None
        kinds.append(_SURFACE_KIND.get(surf.type if surf else "", "freeform"))
    return kinds


def aspect_items(
    ents: dict[int, Entity], aspect: int, seen: set[int] | None = None, *, targets: bool = False
) -> list[int]:
    """The items a shape aspect names (its GEOMETRIC_ITEM_SPECIFIC_USAGEs and ITEM_IDENTIFIED_REPRESENTATION_USAGEs),
    and those of the aspects composed into it (not a DATUM's); ``targets``: a datum target's, the feature's it
    lies on too."""
    seen = set() if seen is None else seen
    if aspect in seen:
        return []
    seen.add(aspect)
    out: list[int] = []
    for e in ents.values():
        if e.type in ("GEOMETRIC_ITEM_SPECIFIC_USAGE", "ITEM_IDENTIFIED_REPRESENTATION_USAGE") and e.refs[:1] == (
            aspect,
        ):
            out += list(e.refs[2:])
        elif e.type == "SHAPE_ASPECT_RELATIONSHIP" and len(e.refs) >= 2 and e.refs[0] == aspect:
            other = ents.get(e.refs[1])
            if other and other.type != "DATUM":
                out += aspect_items(ents, e.refs[1], seen, targets=targets)
        elif targets and e.type == "FEATURE_FOR_DATUM_TARGET_RELATIONSHIP" and len(e.refs) >= 2 and e.refs[1] == aspect:
            out += aspect_items(ents, e.refs[0], seen, targets=True)  # a datum target: the face it lies on
    return out


def _aspect_faces(ents: dict[int, Entity], aspect: int, seen: set[int]) -> list[int]:
    """Faces of a shape aspect: its own items, and those of the aspects composed into it."""
    return [
        r for r in aspect_items(ents, aspect, seen, targets=True) if ents.get(r) and ents[r].type == "ADVANCED_FACE"
    ]


def _target_points(ents: dict[int, Entity], aspect: int) -> list[list[float]]:
    """Coordinates of a placed datum target's point(s) (GEOMETRIC_ITEM_SPECIFIC_USAGE to a
    CARTESIAN_POINT), file units."""
    pts = []
    for e in ents.values():
        if e.type == "FEATURE_FOR_DATUM_TARGET_RELATIONSHIP" and len(e.refs) >= 2 and e.refs[1] == aspect:
            pts += _target_points(ents, e.refs[0])
        if e.type == "GEOMETRIC_ITEM_SPECIFIC_USAGE" and e.refs[:1] == (aspect,):
            for r in e.refs[2:]:
                if ents.get(r) and ents[r].type == "CARTESIAN_POINT":
                    nums = numbers(ents[r])
                    if len(nums) >= 3:
                        pts.append([float(v) for v in nums[:3]])
    return pts


def datum_targets(ents: dict[int, Entity]) -> dict[str, list[list[float]]]:
    """Datum letter -> target points (for datums set up by point targets)."""
    letters = {eid: e.strings[-1] for eid, e in ents.items() if e.type == "DATUM" and e.strings}
    out: dict[str, list[list[float]]] = {}
    for e in ents.values():
        if e.type == "SHAPE_ASPECT_RELATIONSHIP" and len(e.refs) >= 2 and e.refs[1] in letters:
            t = ents.get(e.refs[0])
            if t and t.type == "PLACED_DATUM_TARGET_FEATURE":
                out.setdefault(letters[e.refs[1]], []).extend(_target_points(ents, e.refs[0]))
    return out


def datum_faces(ents: dict[int, Entity]) -> dict[str, list[int]]:
    """Datum letter -> ADVANCED_FACE ids of its datum feature(s)."""
    letters = {eid: e.strings[-1] for eid, e in ents.items() if e.type == "DATUM" and e.strings}
    out: dict[str, list[int]] = {}
    for e in ents.values():
        if e.type == "SHAPE_ASPECT_RELATIONSHIP" and len(e.refs) >= 2 and e.refs[1] in letters:
            letter = letters[e.refs[1]]
            faces = _aspect_faces(ents, e.refs[0], set()) + _aspect_faces(ents, e.refs[1], set())
            out.setdefault(letter, [])
            out[letter] += [f for f in faces if f not in out[letter]]
    return out


MAX_NESTING = 1000  # parentheses deeper than this are no part a CAD system writes (they nest a dozen deep)


def max_nesting(text: str, *, chunk: int = 1 << 24) -> int:
    """The deepest nesting of parentheses outside strings: OpenCascade's Part 21 parser recurses once per
    level and crashes the process (a stack overflow, no exception) on a hostile file nested ~100,000 deep."""
    import numpy as np

    bare = _STRING.sub("''", text).encode("ascii", "replace")
    deepest, depth = 0, 0
    for start in range(0, len(bare), chunk):
        a = np.frombuffer(bare, np.uint8, count=min(chunk, len(bare) - start), offset=start)
        d = np.cumsum((a == 40).astype(np.int32) - (a == 41).astype(np.int32)) + depth
        if len(d):
            deepest, depth = max(deepest, int(d.max())), int(d[-1])
    return deepest
