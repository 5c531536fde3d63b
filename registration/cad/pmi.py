"""Semantic PMI of a STEP AP242 file: geometric tolerances, datums and dimensions.

Read with OpenCascade's XCAF GD&T reader (``XCAFDoc_DimTolTool``); faces are the B-rep face
indices of :mod:`scanqc.registration.cad.brep`. Datum features OpenCascade does not link to faces, and
datums set up by point targets, come from the Part 21 text (:mod:`scanqc.registration.cad.part21`).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class GeomTolerance:
    """One feature control frame. ``kind``: flatness, straightness, circularity, cylindricity,
    parallelism, perpendicularity, angularity, position, concentricity, coaxiality, symmetry,
    profile_of_line, profile_of_surface, circular_runout, total_runout. ``diameter_zone``: the zone
    is a cylinder (the value is its diameter). ``material``: "M", "L" or "" (RFS)."""

    name: str
    kind: str
    tolerance: float
    datums: tuple[str, ...]
    faces: tuple[int, ...]
    diameter_zone: bool = False
    material: str = ""
    modifiers: tuple[str, ...] = ()
    elements: tuple = ()  # supplemental curves it is placed on (scanqc.registration.cad.supplemental.CurveElement)
    unread: tuple[str, ...] = ()  # supplemental items it names that could not be read (their entity types)


@dataclass(frozen=True)
class Dimension:
    """A toleranced dimension: ``kind`` (diameter, radius, thickness, distance, angle, ...), nominal
    ``value`` and limits ``value - lower`` .. ``value + upper`` (None when the file gives no
    plus/minus tolerance); ``faces`` the first and (for distances) second face sets."""

    name: str
    kind: str
    value: float
    lower: float | None
    upper: float | None
    faces: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class Datum:
    letter: str
    faces: tuple[int, ...]
    targets: tuple[tuple[float, float, float], ...] = ()
    areas: tuple = ()  # area and line targets (scanqc.registration.cad.targets.TargetArea)


@dataclass(frozen=True)
class Pmi:
    tolerances: tuple[GeomTolerance, ...] = ()
    dimensions: tuple[Dimension, ...] = ()
    datums: dict = field(default_factory=dict)  # letter -> Datum
    notes: tuple[str, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.tolerances and not self.dimensions


_GT_KINDS = {
    "Flatness": "flatness",
    "Straightness": "straightness",
    "CircularityOrRoundness": "circularity",
    "Cylindricity": "cylindricity",
    "Parallelism": "parallelism",
    "Perpendicularity": "perpendicularity",
    "Angularity": "angularity",
    "Position": "position",
    "Concentricity": "concentricity",
    "Coaxiality": "coaxiality",
    "Symmetry": "symmetry",
    "ProfileOfLine": "profile_of_line",
    "ProfileOfSurface": "profile_of_surface",
    "CircularRunout": "circular_runout",
    "TotalRunout": "total_runout",
}
_DIM_KINDS = {
    "Size_Diameter": "diameter",
    "Size_Radius": "radius",
    "Size_SphericalDiameter": "spherical_diameter",
    "Size_SphericalRadius": "spherical_radius",
    "Size_Thickness": "thickness",
    "Size_Angular": "angle",
    "Location_LinearDistance": "distance",
    "Location_Angular": "angle_between",
}


def _enum_name(v, prefix: str) -> str:
    return str(v).rsplit(".", 1)[-1].replace(prefix, "")


def _ref_faces(dt_cls, label, face_index) -> tuple[list[int], list[int]]:
    from OCP.OCP.collections import Sequence_TDF_Label as Seq

    first, second = Seq(), Seq()
    dt_cls.GetRefShapeLabel_s(label, first, second)
    return face_index(first), face_index(second)


def _limits(o, k: float) -> tuple[float | None, float | None]:
    """A dimension's (minus, plus) tolerance, scaled by ``k``: from its plus/minus values, or from its limits
    when the drawing writes them as a range (35.000 - 35.200: ``IsDimWithRange``); (None, None) for neither."""
    if o.IsDimWithPlusMinusTolerance():
        return float(o.GetLowerTolValue()) * k, float(o.GetUpperTolValue()) * k
    if o.IsDimWithRange():
        value, lo, hi = float(o.GetValue()), float(o.GetLowerBound()), float(o.GetUpperBound())
        if lo <= hi and (lo or hi):
            return (value - lo) * k if lo else 0.0, (hi - value) * k
    return None, None


def _geom_tolerances(dt, face_index, scale: float) -> tuple[list, dict]:
    """OpenCascade's geometric tolerances (lengths times ``scale``) and their count by kind."""
    from OCP.OCP.collections import Sequence_TDF_Label as Seq
    from OCP.XCAFDoc import XCAFDoc_Datum, XCAFDoc_DimTolTool, XCAFDoc_GeomTolerance

    tols: list = []
    counts: dict = {}
    labels = Seq()
    dt.GetGeomToleranceLabels(labels)
    for i in range(1, labels.Length() + 1):
        L = labels.Value(i)
        o = XCAFDoc_GeomTolerance.Set_s(L).GetObject()
        raw = _enum_name(o.GetType(), "XCAFDimTolObjects_GeomToleranceType_")
        kind = _GT_KINDS.get(raw, raw.lower())
        counts[kind] = counts.get(kind, 0) + 1
        faces, _ = _ref_faces(XCAFDoc_DimTolTool, L, face_index)
        ds = Seq()
        XCAFDoc_DimTolTool.GetDatumWithObjectOfTolerLabels_s(L, ds)
        datums = []
        for j in range(1, ds.Length() + 1):
            d = XCAFDoc_Datum.Set_s(ds.Value(j)).GetObject()
            datums.append((d.GetPosition(), d.GetName().ToCString()))
        letters = tuple(dict.fromkeys(n for _, n in sorted(datums, key=lambda x: x[0])))
        mat = _enum_name(o.GetMaterialRequirementModifier(), "XCAFDimTolObjects_GeomToleranceMatReqModif_")
        mods = tuple(_enum_name(m, "XCAFDimTolObjects_GeomToleranceModif_").lower() for m in o.GetModifiers())
        tols.append(
            GeomTolerance(
                name=f"{kind.replace('_', ' ')} {counts[kind]}",
                kind=kind,
                tolerance=float(o.GetValue()) * scale,
                datums=letters,
                faces=tuple(faces),
                diameter_zone=_enum_name(o.GetTypeOfValue(), "XCAFDimTolObjects_GeomToleranceTypeValue_") != "None",
                material="" if mat == "None" else mat,
                modifiers=mods,
            )
        )
    return tols, counts


def read_pmi(
    doc,
    shape_tool,
    face_index,
    scale: float,
    part21_datums: dict,
    part21_targets: dict,
    part21_areas: dict | None = None,
    supplemental: list | None = None,
) -> Pmi:
    """The document's geometric tolerances, dimensions and datums (lengths times ``scale``)."""
    from OCP.OCP.collections import Sequence_TDF_Label as Seq
    from OCP.XCAFDoc import XCAFDoc_Dimension, XCAFDoc_DimTolTool, XCAFDoc_DocumentTool

    dt = XCAFDoc_DocumentTool.DimTolTool_s(doc.Main())
    tols, counts = _geom_tolerances(dt, face_index, scale)
    dims = []
    labels = Seq()
    dt.GetDimensionLabels(labels)
    dcount: dict = {}
    for i in range(1, labels.Length() + 1):
        L = labels.Value(i)
        o = XCAFDoc_Dimension.Set_s(L).GetObject()
        raw = _enum_name(o.GetType(), "XCAFDimTolObjects_DimensionType_")
        if raw not in _DIM_KINDS:
            continue  # presentation-only and unlabelled location dimensions carry no value to check
        kind = _DIM_KINDS[raw]
        k = 1.0 if kind in ("angle", "angle_between") else scale
        first, second = _ref_faces(XCAFDoc_DimTolTool, L, face_index)
        dcount[kind] = dcount.get(kind, 0) + 1
        lower, upper = _limits(o, k)
        dims.append(
            Dimension(
                name=f"{kind.replace('_', ' ')} {dcount[kind]}",
                kind=kind,
                value=float(o.GetValue()) * k,
                lower=lower,
                upper=upper,
                faces=tuple(tuple(s) for s in (first, second) if s),
            )
        )
    tols = with_supplemental(tols, supplemental or [], counts)
    return Pmi(
        tolerances=tuple(tols),
        dimensions=tuple(dims),
        datums=_datums(tols, part21_datums, part21_targets, part21_areas or {}),
    )


def with_supplemental(tols: list, found: list, counts: dict) -> list:
    """The tolerances with those placed on supplemental geometry (:mod:`scanqc.registration.cad.supplemental`):
    one OpenCascade read without faces (same kind and value) gets its curves; one it dropped is added."""
    from dataclasses import replace

    out = list(tols)
    for s in found:
        i = next(
            (
                i
                for i, t in enumerate(out)
                if not t.faces
                and not t.elements
                and t.kind == s.kind
                and abs(t.tolerance - s.value) <= 1e-9 * max(1.0, s.value)
            ),
            None,
        )
        if i is not None:
            out[i] = replace(out[i], elements=s.elements, unread=s.unread)
            continue
        counts[s.kind] = counts.get(s.kind, 0) + 1
        out.append(
            GeomTolerance(
                name=f"{s.kind.replace('_', ' ')} {counts[s.kind]}",
                kind=s.kind,
                tolerance=s.value,
                datums=s.datums,
                faces=(),
                material=s.material,
                elements=s.elements,
                unread=s.unread,
            )
        )
    return out


def _datums(tols, faces: dict, targets: dict, areas: dict) -> dict:
    """Letter -> Datum: every letter a tolerance names or the Part 21 text defines, with its faces, point targets
    and area targets (file units already)."""
    letters = sorted({d for t in tols for d in t.datums} | set(faces) | set(targets) | set(areas))
    return {
        a: Datum(
            letter=a,
            faces=tuple(faces.get(a, ())),
            targets=tuple(tuple(float(c) for c in p) for p in targets.get(a, ())),
            areas=tuple(areas.get(a, ())),
        )
        for a in letters
    }
