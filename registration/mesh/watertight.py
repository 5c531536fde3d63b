"""Meshes people can use: duplicate and degenerate faces out, non-manifold edges and vertices
repaired, stray pieces dropped, holes closed, a triangle budget met by quadric decimation, through
pymeshlab (MeshLab's filters); then checked, not assumed: the result says whether it is closed and
manifold (every edge shared by exactly two consistently wound faces)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.registration.errors import InputError, ParameterError
from scanqc.registration.geometry import Mesh


@dataclass(frozen=True)
class RepairReport:
    triangles_before: int
    triangles_after: int
    boundary_edges_before: int  # edges on one face only (the rims of holes)
    boundary_edges_after: int
    non_manifold_before: int  # edges on three or more faces, and vertices joining separate fans
    non_manifold_after: int
    pieces_removed: int  # connected pieces under 1 % of the largest one's faces
    watertight: bool  # closed, manifold, consistently oriented: checked on the result
    decimated: bool

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    @property
    def summary(self) -> str:
        state = "watertight and manifold" if self.watertight else "NOT watertight"
        return (
            f"{state}: {self.triangles_before:,} -> {self.triangles_after:,} triangles, boundary edges "
            f"{self.boundary_edges_before:,} -> {self.boundary_edges_after:,}, non-manifold "
            f"{self.non_manifold_before:,} -> {self.non_manifold_after:,}, {self.pieces_removed} stray piece(s) removed"
        )


def _measures(ms) -> tuple[int, int]:
    t = ms.get_topological_measures()
    return int(t["boundary_edges"]), int(t["non_two_manifold_edges"]) + int(t["non_two_manifold_vertices"])


def _checked(V: np.ndarray, F: np.ndarray) -> bool:
    import trimesh

    tm = trimesh.Trimesh(V, F, process=False)
    return bool(len(F) and tm.is_watertight and tm.is_winding_consistent)


def make_watertight(
    mesh: Mesh, *, max_triangles: int | None = None, max_hole_edges: int | None = None
) -> tuple[Mesh, RepairReport]:
    """Repair ``mesh`` into a closed 2-manifold (holes of up to ``max_hole_edges`` boundary edges closed;
    default: all), decimated to at most ``max_triangles``. Returns the mesh and what was done; the
    report's ``watertight`` is measured on the result."""
    import pymeshlab

    if max_triangles is not None and (not isinstance(max_triangles, int) or max_triangles < 4):
        raise ParameterError(f"max_triangles must be an integer of at least 4, got {max_triangles!r}")
    if len(mesh.faces) == 0:
        raise InputError("the mesh has no triangles to repair", path=mesh.name or None)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(
        pymeshlab.Mesh(np.ascontiguousarray(mesh.vertices, np.float64), np.ascontiguousarray(mesh.faces, np.int32))
    )
    n0 = ms.current_mesh().face_number()
    b0, nm0 = _measures(ms)
    ms.clear()
    ms.add_mesh(pymeshlab.Mesh(np.ascontiguousarray(mesh.vertices, np.float64), _without_fins(mesh.faces)))
    _clean(ms)
    pieces = _drop_strays(ms)
    _manifold(ms)
    _close(ms, max_hole_edges)
    m = ms.current_mesh()
    closed = (np.array(m.vertex_matrix(), np.float64), np.array(m.face_matrix(), np.int32))
    decimated = max_triangles is not None and len(closed[1]) > max_triangles
    for attempt in range(ATTEMPTS if decimated else 1):
        if decimated:  # from the closed mesh each time, to a target a little lower after a failed try
            ms = _fresh(*closed)
            _decimate(ms, int(max_triangles * (1 - 0.01 * attempt)), max_triangles, max_hole_edges)
        V, F, b1, nm1, ok = _result(ms)
        if ok:
            break
    rep = RepairReport(
        triangles_before=n0,
        triangles_after=len(F),
        boundary_edges_before=b0,
        boundary_edges_after=b1,
        non_manifold_before=nm0,
        non_manifold_after=nm1,
        pieces_removed=pieces,
        watertight=ok,
        decimated=decimated,
    )
    return Mesh(V, F, mesh.name), rep


ATTEMPTS = 4  # decimations tried (MeshLab's collapses now and then leave a flaw its own repairs do not mend)


def _fresh(V: np.ndarray, F: np.ndarray):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(V, F))
    return ms


def _decimate(ms, target: int, max_triangles: int, max_hole_edges) -> None:
    """Quadric edge collapses to ``max_triangles`` at most, the mesh mended after each pass (a few faces more, hence
    the loop)."""
    while ms.current_mesh().face_number() > max_triangles and target > 4:
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=int(target), preservenormal=True, preservetopology=True, qualitythr=0.3, autoclean=True
        )
        _close(ms, max_hole_edges)
        target -= ms.current_mesh().face_number() - max_triangles + 8


def _result(ms) -> tuple[np.ndarray, np.ndarray, int, int, bool]:
    """The mesh's arrays with a consistent outward winding, its boundary and non-manifold counts and
    whether it checks out as watertight (trimesh's own test, not MeshLab's alone)."""
    m = ms.current_mesh()
    V, F = _winding_fixed(np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64))
    b1, nm1 = _measures(ms)
    return V, F, b1, nm1, _checked(V, F) and b1 == 0 and nm1 == 0


def decimate(mesh: Mesh, max_triangles: int) -> tuple[Mesh, RepairReport]:
    """Quadric edge collapse to at most ``max_triangles`` (topology preserved), nothing else repaired."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(
        pymeshlab.Mesh(np.ascontiguousarray(mesh.vertices, np.float64), np.ascontiguousarray(mesh.faces, np.int32))
    )
    n0, (b0, nm0) = ms.current_mesh().face_number(), _measures(ms)
    if n0 > max_triangles:
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=int(max_triangles), preservenormal=True, preservetopology=True, qualitythr=0.3, autoclean=True
        )
    m = ms.current_mesh()
    V, F = np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)
    b1, nm1 = _measures(ms)
    return Mesh(V, F, mesh.name), RepairReport(
        n0, len(F), b0, b1, nm0, nm1, 0, _checked(V, F) and b1 == 0 and nm1 == 0, n0 > max_triangles
    )


def _close(ms, max_hole_edges) -> None:
    """Clean, make manifold, close the holes and orient coherently, until the mesh checks out (4 rounds at most)."""
    for _ in range(4):
        _clean(ms)
        _manifold(ms)
        b, _ = _measures(ms)
        if b:
            ms.meshing_close_holes(
                maxholesize=int(max_hole_edges or 2 * b + 30), newfaceselected=False, selfintersection=False
            )
        ms.meshing_re_orient_faces_coherently()
        if _measures(ms) != (0, 0):
            continue
        m = ms.current_mesh()
        if _checked(m.vertex_matrix(), m.face_matrix()) or not _cut_seam(ms):
            return  # checks out, or only its winding is left to fix (_winding_fixed)
        # closed and manifold but one-sided: cut open where it twists, closed again next round


def _cut_seam(ms) -> int:
    """A closed manifold that no winding makes consistent is one-sided (a twist, as in a Möbius band:
    Poisson's isosurface can pinch where two sheets touch, and merging their vertices twists it).
    Orient it breadth first (trimesh); the edges both faces then walk the same way are the seam
    where it twists. The faces around the seam are taken out (the surface is two-sided without
    them) so that the hole they leave is closed like any other. Returns the faces taken out."""
    import pymeshlab
    import trimesh

    m = ms.current_mesh()
    V, F = np.asarray(m.vertex_matrix(), np.float64), np.asarray(m.face_matrix(), np.int64)
    tm = trimesh.Trimesh(V, F, process=False)
    trimesh.repair.fix_winding(tm)
    F = np.asarray(tm.faces, np.int64)
    directed = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = directed[:, 0] * len(V) + directed[:, 1]
    uniq, count = np.unique(key, return_counts=True)
    seam = np.isin(key, uniq[count > 1]).reshape(-1, 3).any(axis=1)
    if not seam.any():
        return 0
    near = np.zeros(len(V), bool)
    near[F[seam].ravel()] = True
    cut = near[F].any(axis=1)  # the seam's faces and every face touching them
    if cut.all():
        return 0  # nothing would be left: reported as it is (not watertight)
    ms.clear()
    ms.add_mesh(pymeshlab.Mesh(V, np.ascontiguousarray(F[~cut], np.int32)))
    return int(cut.sum())


def _winding_fixed(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closed manifold whose faces MeshLab's re-orientation left inconsistent (it happens after
    decimation): trimesh's breadth-first winding fix; and a closed one turned inside out (negative
    volume) turned outward."""
    import trimesh

    tm = trimesh.Trimesh(V, F, process=False)
    if tm.is_watertight:
        if not tm.is_winding_consistent:
            trimesh.repair.fix_winding(tm)
        if tm.is_winding_consistent:
            trimesh.repair.fix_inversion(tm)
    return np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64)


def _without_fins(F: np.ndarray) -> np.ndarray:
    """The faces without dangling ones: a face with a corner no other face uses (a fin on an edge,
    a stray sliver) is not part of any closed surface, and MeshLab's non-manifold repair would keep
    it and drop the surface's own face instead."""
    F = np.asarray(F, np.int64)
    for _ in range(3):
        use = np.bincount(F.ravel(), minlength=int(F.max()) + 1)
        fin = (use[F] == 1).any(axis=1)
        if not fin.any():
            break
        F = F[~fin]
    return np.ascontiguousarray(F, np.int32)


def _clean(ms) -> None:
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()


def _manifold(ms) -> None:
    """Non-manifold edges (three or more faces) lose their smallest faces; non-manifold vertices are split."""
    for _ in range(3):
        ms.meshing_repair_non_manifold_edges(method=0)
        ms.meshing_repair_non_manifold_vertices(vertdispratio=0)
        ms.meshing_remove_unreferenced_vertices()
        if _measures(ms)[1] == 0:
            break


def _drop_strays(ms) -> int:
    """Remove connected pieces under 1 % of the largest one's faces (scan debris, floaters)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = ms.current_mesh()
    F = np.asarray(m.face_matrix(), np.int64)
    n = m.vertex_number()
    if len(F) == 0:
        return 0
    rows, cols = np.r_[F[:, 0], F[:, 1]], np.r_[F[:, 1], F[:, 2]]
    _, label = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    sizes = np.bincount(label[F[:, 0]])
    sizes = sizes[sizes > 0]
    keep = int(np.ceil(0.01 * sizes.max()))
    small = int((sizes < keep).sum())
    if small:
        ms.meshing_remove_connected_component_by_face_number(mincomponentsize=keep, removeunref=True)
    return small
