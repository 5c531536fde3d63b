"""Read a STEP file into a triangle mesh that knows its B-rep faces and the part's PMI."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from scanqc.registration.cad import part21
from scanqc.registration.cad.brep import build_brep, faces_of, mesh_shape
from scanqc.registration.cad.pmi import Pmi, read_pmi
from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh


def available() -> bool:
    try:
        import OCP.STEPCAFControl  # noqa: F401
    except ImportError:
        return False
    return True


def _document(path: Path):
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document

    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    reader = STEPCAFControl_Reader()
    reader.SetGDTMode(True)
    reader.SetNameMode(True)
    if reader.ReadFile(str(path)) != IFSelect_RetDone or not reader.Transfer(doc):
        raise InputError("cannot read mesh (not a valid STEP file)", path=str(path))
    return doc


def _shape(doc, path: Path):
    from OCP.BRep import BRep_Builder
    from OCP.OCP.collections import Sequence_TDF_Label as Seq
    from OCP.TopoDS import TopoDS_Compound
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    labels = Seq()
    st.GetFreeShapes(labels)
    shapes = [st.GetShape_s(labels.Value(i)) for i in range(1, labels.Length() + 1)]
    shapes = [s for s in shapes if not s.IsNull()]
    if not shapes:
        raise InputError("the STEP file holds no shape", path=str(path))
    if len(shapes) == 1:
        return st, shapes[0]
    comp, b = TopoDS_Compound(), BRep_Builder()
    b.MakeCompound(comp)
    for s in shapes:
        b.Add(comp, s)
    return st, comp


def read_step(path: Path, *, relative_deflection: float = 2e-5) -> Mesh:
    """The part as a :class:`Mesh` (file units) whose ``brep`` holds the faces and the PMI.

    ``relative_deflection`` : the tessellation's chord error as a share of the part's diagonal
    (2e-5: 4 micrometres on a 200 mm part); deviations are then taken to the exact analytic
    surfaces (:mod:`scanqc.registration.cad.exact`), so the chords never show in the map."""
    from scanqc.registration.kernels.quiet import native_quiet

    text = Path(path).read_text(errors="replace")
    ents = part21.parse(text)
    units = part21.length_unit(ents)
    scale = 1.0 / part21.MM_PER[units]  # OpenCascade works in mm
    with native_quiet(True):
        doc = _document(path)
        st, shape = _shape(doc, path)
        from OCP.Bnd import Bnd_Box
        from OCP.BRepBndLib import BRepBndLib

        box = Bnd_Box()
        BRepBndLib.Add_s(shape, box)
        diag = float(np.sqrt(box.SquareExtent())) if not box.IsVoid() else 0.0
        if not diag > 0:
            raise InputError("the STEP file holds no geometry", path=str(path))
        mesh_shape(shape, deflection=relative_deflection * diag)
        faces, imap = faces_of(shape)
        V, F, brep = build_brep(faces, scale=scale, units=units)
        pmi, notes = _pmi(doc, st, imap, scale, ents, brep)
    if len(F) == 0:
        raise InputError("no triangles could be read", path=str(path))
    brep = replace(brep, pmi=pmi, notes=notes, deflection=relative_deflection * diag * scale)
    return Mesh(V, F, str(path), None, units, brep=brep)


def _pmi(doc, st, imap, scale, ents, brep) -> tuple[Pmi, tuple[str, ...]]:
    """The PMI, with the datum faces OpenCascade missed taken from the Part 21 text when that
    text's face order provably matches OpenCascade's (same count, same surface kinds)."""
    from OCP.OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IndexedMap
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp

    def face_index(seq) -> list[int]:
        out: list[int] = []
        for j in range(1, seq.Length() + 1):
            sub = IndexedMap()
            TopExp.MapShapes_s(st.GetShape_s(seq.Value(j)), TopAbs_FACE, sub)
            out += [imap.FindIndex(sub.FindKey(k)) for k in range(1, sub.Extent() + 1)]
        return [i for i in out if i > 0]

    notes = []
    kinds = [f.kind for f in brep.faces]
    orders = part21.face_orders(ents)
    order = next(
        (
            o
            for o in orders
            if len(o) == len(kinds)
            and all(a == b or "freeform" in (a, b) for a, b in zip(part21.face_kinds(ents, o), kinds))
        ),
        None,
    )
    datum_faces: dict = {}
    if order is not None:
        pos = {eid: i + 1 for i, eid in enumerate(order)}
        datum_faces = {k: [pos[f] for f in v if f in pos] for k, v in part21.datum_faces(ents).items()}
    elif any(orders):
        notes.append(
            "datum features could not be matched to the B-rep faces (the file's face order differs from "
            "OpenCascade's): datums are taken from the tolerances' own faces only"
        )
    try:
        from scanqc.registration.cad.supplemental import on_supplemental
        from scanqc.registration.cad.targets import target_areas

        pmi = read_pmi(
            doc,
            st,
            face_index,
            scale,
            datum_faces,
            part21.datum_targets(ents),
            target_areas(ents),
            on_supplemental(ents),
        )
    except Exception as e:
        return Pmi(notes=(f"the PMI could not be read ({type(e).__name__})",)), tuple(notes)
    if pmi.empty:
        notes.append(
            "the STEP file holds no semantic PMI (geometric tolerances or dimensions): features are "
            "measured, nothing is judged against the drawing"
        )
    return pmi, tuple(notes)
