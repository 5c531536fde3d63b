"""A STEP part as a B-rep: its faces with their exact surfaces, tessellated per face.

OpenCascade (``cadquery-ocp-novtk``) reads the file into an XCAF document (so its PMI can be read
too, :mod:`scanqc.registration.cad.pmi`). Faces are numbered 1.. in OpenCascade's indexed-map order of the
shape (``TopExp.MapShapes``), which follows the shells' face lists in the file. Each face keeps
its surface kind and nominal parameters (plane: point, normal; cylinder: axis point, axis
direction, diameter; cone: apex, axis direction, half angle, with the signed semi-angle, reference point and
diameter; sphere: centre, diameter; torus:
centre, axis, major and minor diameter), its area and the triangles of its own tessellation (a
``face`` index per triangle). Lengths are in millimetres, OpenCascade's default, unless the file
declares inches or metres (then those).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

KINDS = ("plane", "cylinder", "cone", "sphere", "torus", "freeform")


@dataclass(frozen=True)
class BRepFace:
    """One B-rep face. ``params`` holds the nominal surface (keys as in the module docstring);
    ``outward`` : True when the surface's own normal points out of the material (the face is not
    reversed in the solid)."""

    index: int  # 1-based, file order
    kind: str
    params: dict
    area: float
    outward: bool = True


@dataclass(frozen=True, eq=False)
class BRep:
    """The faces of a part and, per triangle of its mesh, the face it belongs to (1-based)."""

    faces: tuple[BRepFace, ...]
    triangle_face: NDArray[np.int64]
    units: str
    pmi: object | None = None  # scanqc.registration.cad.pmi.Pmi when the file holds semantic PMI
    deflection: float = 0.0  # the tessellation's chord error (file units); 0: not a tessellation of exact faces
    notes: tuple[str, ...] = field(default_factory=tuple)

    def face(self, index: int) -> BRepFace:
        return self.faces[index - 1]


def _vec(d) -> list[float]:
    return [float(d.X()), float(d.Y()), float(d.Z())]


def _surface(face, scale: float) -> tuple[str, dict]:
    """Kind and nominal parameters of one face's surface, lengths times ``scale``."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Cone, GeomAbs_Cylinder, GeomAbs_Plane, GeomAbs_Sphere, GeomAbs_Torus

    s = BRepAdaptor_Surface(face, True)
    t = s.GetType()
    p = lambda pt: [scale * v for v in _vec(pt)]  # noqa: E731
    if t == GeomAbs_Plane:
        ax = s.Plane().Position()
        return "plane", {"point": p(ax.Location()), "normal": _vec(ax.Direction())}
    if t == GeomAbs_Cylinder:
        c = s.Cylinder()
        ax = c.Position()
        return "cylinder", {
            "axis_point": p(ax.Location()),
            "axis_dir": _vec(ax.Direction()),
            "diameter": 2 * scale * c.Radius(),
        }
    if t == GeomAbs_Cone:
        c = s.Cone()
        return "cone", {
            "apex": p(c.Apex()),
            "axis_dir": _vec(c.Position().Direction()),
            "half_angle": abs(float(c.SemiAngle())),
            "semi_angle": float(c.SemiAngle()),
            "ref_point": p(c.Position().Location()),
            "ref_diameter": 2 * scale * c.RefRadius(),
        }
    if t == GeomAbs_Sphere:
        c = s.Sphere()
        return "sphere", {"center": p(c.Location()), "diameter": 2 * scale * c.Radius()}
    if t == GeomAbs_Torus:
        c = s.Torus()
        return "torus", {
            "center": p(c.Location()),
            "axis_dir": _vec(c.Position().Direction()),
            "major_diameter": 2 * scale * c.MajorRadius(),
            "minor_diameter": 2 * scale * c.MinorRadius(),
        }
    return "freeform", {}


def _area(face, scale: float) -> float:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    g = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, g)
    return float(g.Mass()) * scale * scale


def _triangles(face) -> tuple[NDArray, NDArray]:
    """Nodes (mm) and triangles of a meshed face, wound along the solid's outward normal."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_REVERSED
    from OCP.TopLoc import TopLoc_Location

    loc = TopLoc_Location()
    tri = BRep_Tool.Triangulation_s(face, loc)
    if tri is None:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    trsf = loc.Transformation()
    V = np.array([_vec(tri.Node(i).Transformed(trsf)) for i in range(1, tri.NbNodes() + 1)], dtype=np.float64)
    F = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)], dtype=np.int64) - 1
    if face.Orientation() == TopAbs_REVERSED:
        F = F[:, ::-1]
    return V, F


def mesh_shape(shape, *, deflection: float):
    """Tessellate every face (OpenCascade's incremental mesher: chord error ``deflection`` in mm,
    0.2 rad angular); nodes on shared edges coincide, so the per-face meshes weld into one."""
    from OCP.BRepMesh import BRepMesh_IncrementalMesh

    BRepMesh_IncrementalMesh(shape, deflection, False, 0.2, True)


def faces_of(shape) -> tuple[list, object]:
    """The shape's faces in index order (1-based in the map) and the indexed map itself."""
    from OCP.OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IndexedMap
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS

    m = IndexedMap()
    TopExp.MapShapes_s(shape, TopAbs_FACE, m)
    return [TopoDS.Face(m.FindKey(i)) for i in range(1, m.Extent() + 1)], m


def build_brep(faces: list, *, scale: float, units: str) -> tuple[NDArray, NDArray, BRep]:
    """Vertices (file units), triangles and the :class:`BRep` of a shape's meshed faces."""
    from OCP.TopAbs import TopAbs_REVERSED

    Vs, Fs, ids, described = [], [], [], []
    base = 0
    for i, f in enumerate(faces, start=1):
        kind, params = _surface(f, scale)
        described.append(
            BRepFace(
                index=i, kind=kind, params=params, area=_area(f, scale), outward=f.Orientation() != TopAbs_REVERSED
            )
        )
        V, F = _triangles(f)
        if len(F):
            Vs.append(V * scale)
            Fs.append(F + base)
            ids.append(np.full(len(F), i, np.int64))
            base += len(V)
    if not Fs:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), BRep(tuple(described), np.zeros(0, np.int64), units)
    V, F = weld(np.concatenate(Vs), np.concatenate(Fs))
    ids = np.concatenate(ids)
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])  # collapsed at a pole or apex
    return V, F[keep], BRep(faces=tuple(described), triangle_face=ids[keep], units=units)


def weld(V: NDArray, F: NDArray) -> tuple[NDArray, NDArray]:
    """Merge vertices that coincide to 1e-9 of the part's size (shared edges of adjacent faces)."""
    q = np.round((V - V.min(0)) / (1e-9 * max(float(np.ptp(V)), 1e-300))).astype(np.int64)
    _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
    return V[first], inv.reshape(-1)[F]
