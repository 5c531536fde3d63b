"""Signed deviation of points from a triangle surface (their statistics: :mod:`.statistics`).

Distances are exact point-to-triangle distances, in float64, on coordinates shifted to the mesh's
centre. Points near the surface (within half a mean edge) are answered by our compiled grid search
(registration/kernels/nearest.py, numba); the others by our compiled bounding-volume hierarchy
(registration/kernels/bvh.py; Open3D's RaycastingScene worked in float32 and lost tens of micrometres on
long thin CAD triangles). Long triangles are split in their own plane (the grid lists a triangle in
every cell it reaches). Against a float64 brute force the error stays under 1e-7 of the part's
size (tests/test_deviation.py); bench/deviation.py compares the speed with CloudCompare's. The sign comes from the
angle-weighted pseudo-normal of the
closest feature (face, edge or vertex; Baerentzen & Aanaes 2005), which is exact for a closed,
consistently wound mesh even where the closest point is an edge or a corner. On a closed mesh a
ray-parity inside/outside test (three rays, through the same hierarchy) cross-checks it; points where the two
disagree, whose closest
point is on an open boundary, or whose offset is nearly tangent to the surface are flagged
``sign_uncertain``. (Where the closest point is inside a face the face normal gives the sign
exactly, so the parity test only runs for edge and vertex closest points.)

Convention: positive = outside the CAD surface (excess material, along the outward normal),
negative = inside (missing material).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh


@dataclass(frozen=True)
class MeshCheck:
    """What the sign of a deviation can rely on."""

    n_faces: int
    watertight: bool
    winding_consistent: bool
    boundary_edges: int
    nonmanifold_edges: int
    degenerate_faces: int
    inverted: bool  # closed mesh whose normals point inwards (signed volume < 0): signs are flipped for it
    messages: tuple[str, ...] = ()

    @property
    def sign_reliable(self) -> bool:
        return self.watertight and self.winding_consistent and self.nonmanifold_edges == 0


def check_mesh(mesh: Mesh) -> MeshCheck:
    """Closedness, manifoldness, winding and orientation of a triangle mesh."""
    F = mesh.faces
    V = mesh.vertices
    areas = mesh.triangle_areas()
    scale = float(np.linalg.norm(np.ptp(V, axis=0))) or 1.0
    degenerate = int(np.sum(areas <= (1e-12 * scale) ** 2))
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    nv = np.int64(len(V))
    _, counts = np.unique(directed.min(1) * nv + directed.max(1), return_counts=True)
    boundary = int(np.sum(counts == 1))
    nonmanifold = int(np.sum(counts > 2))
    _, dcounts = np.unique(directed[:, 0] * nv + directed[:, 1], return_counts=True)
    winding_ok = bool(np.all(dcounts == 1))  # two faces using an edge in the same direction: flipped face
    watertight = boundary == 0 and nonmanifold == 0
    vol = float(np.sum(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])))) / 6.0
    inverted = watertight and winding_ok and vol < 0
    msgs = []
    if boundary:
        msgs.append(f"CAD mesh is not closed: {boundary} boundary edges (holes); signs near them are flagged uncertain")
    if nonmanifold:
        msgs.append(f"CAD mesh has {nonmanifold} non-manifold edges")
    if not winding_ok:
        msgs.append("CAD mesh winding is inconsistent (some faces are flipped): signs near them cannot be trusted")
    if inverted:
        msgs.append(
            "CAD mesh normals point inwards (negative volume): deviation signs are flipped to follow the outward normal"
        )
    if degenerate:
        msgs.append(f"CAD mesh has {degenerate} zero-area faces")
    return MeshCheck(len(F), watertight, winding_ok, boundary, nonmanifold, degenerate, inverted, tuple(msgs))


class Surface:
    """A triangle mesh prepared for closest-point queries and signed distances."""

    def __init__(self, mesh: Mesh) -> None:
        if len(mesh.faces) == 0:
            raise InputError("CAD mesh has no triangles", path=mesh.name or None)
        self.mesh = mesh
        self.check = check_mesh(mesh)
        V, F = mesh.vertices, mesh.faces
        self.origin = (V.min(0) + V.max(0)) / 2.0
        # Long thin CAD triangles reach across many grid cells and their bounding spheres prune
        # nothing: split them (in their own plane: the surface is unchanged) to at most 1/20 of
        # the diagonal.
        max_edge = float(np.linalg.norm(np.ptp(V, axis=0))) / 20.0
        edges = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)
        self.face_of = np.arange(len(F))  # subdivided face -> face of the input mesh
        if edges.max() > max_edge:
            from scanqc.registration.mesh.subdivide import split_long_edges

            V, F, self.face_of = split_long_edges(V, F, max_edge)
        self._face_of_index = np.ascontiguousarray(self.face_of, dtype=FACE_INDEX)
        Vl = V - self.origin
        self._V, self._F = Vl, F
        fn = np.cross(Vl[F[:, 1]] - Vl[F[:, 0]], Vl[F[:, 2]] - Vl[F[:, 0]])
        fl = np.linalg.norm(fn, axis=1, keepdims=True)
        self.face_normals = fn / np.where(fl > 0, fl, 1.0)
        flip = -1.0 if self.check.inverted else 1.0
        self._flip = flip
        self._vertex_pn, self._edge_pn, self._edge_boundary, self._vertex_boundary = self._pseudo_normals()
        from scanqc.registration.kernels.nearest import (
            TriangleGrid,
        )  # exact float64 grid search near the surface; the hierarchy beyond

        self._grid: TriangleGrid | None = TriangleGrid(Vl, F)
        # scanqc.registration.kernels.bvh.TriangleTree: points beyond the grid's reach, ray parity (built when first
        # needed)
        self._tree = None
        self._tiny = 1e-9 * max(float(np.linalg.norm(np.ptp(Vl, axis=0))), 1e-300)
        self._exact = self._exact_faces(mesh)

    def _occupied(self, local: NDArray) -> NDArray[np.bool_]:
        """Ray-parity inside test of local points (scanqc.registration.kernels.bvh: three rays, the majority)."""
        return self._hierarchy().inside(local)

    def _exact_faces(self, mesh: Mesh):
        """A STEP part's exact surfaces (scanqc.registration.cad.exact), checked against its triangles."""
        brep = getattr(mesh, "brep", None)
        if brep is None or not getattr(brep, "deflection", 0.0) > 0:
            return None
        from scanqc.registration.cad.exact import agreeing_triangles

        margin = 1e3 * self._tiny
        ok = agreeing_triangles(brep, mesh.vertices, mesh.faces, margin)
        return (brep, ok, margin) if ok.any() else None

    def _pseudo_normals(self):
        V, F, N = self._V, self._F, self.face_normals
        nv = len(V)
        # angle-weighted vertex pseudo-normals
        vpn = np.zeros((nv, 3))
        for k in range(3):
            a, b, c = V[F[:, k]], V[F[:, (k + 1) % 3]], V[F[:, (k + 2) % 3]]
            u, w = b - a, c - a
            cosang = np.einsum("ij,ij->i", u, w) / np.maximum(
                np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300
            )
            ang = np.arccos(np.clip(cosang, -1, 1))
            np.add.at(vpn, F[:, k], N * ang[:, None])
        vpn /= np.maximum(np.linalg.norm(vpn, axis=1, keepdims=True), 1e-300)
        # edge pseudo-normals: sum of the (two) faces sharing the edge; edge k of a face joins vertex k and k+1
        e = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1).reshape(-1, 2)
        e = np.sort(e, axis=1)
        _, inv, counts = np.unique(e[:, 0] * np.int64(nv) + e[:, 1], return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        esum = np.zeros((counts.size, 3))
        np.add.at(esum, inv, np.repeat(N, 3, axis=0))
        epn = esum[inv].reshape(-1, 3, 3)
        epn /= np.maximum(np.linalg.norm(epn, axis=2, keepdims=True), 1e-300)
        eb = (counts[inv] == 1).reshape(-1, 3)
        vb = np.zeros(nv, dtype=bool)
        bnd = e[counts[inv] == 1]
        vb[bnd.ravel()] = True
        return vpn, epn, eb, vb

    # ------------------------------------------------------------------ queries
    def closest(self, points: NDArray, *, within: float | None = None) -> dict:
        """Closest surface points of (N, 3) points given in the mesh's (file) frame: local query
        points, closest points (local), triangle ids (of the split mesh) and barycentric (u, v), all
        exact in float64. ``within``: only triangles nearer than that are looked for (face -1, and
        nothing else meaningful, for the points with none)."""
        P = np.asarray(points, dtype=np.float64) - self.origin
        limit = np.inf if within is None else float(within)
        if self._grid is not None:
            face, q, W = self._grid.nearest(P)
            uv = W[:, 1:]
            far = np.flatnonzero(face < 0)
            if len(far) and limit > self._grid.r:
                f2, q2, uv2 = self._far(P[far], limit)
                face[far], q[far], uv[far] = f2, q2, uv2
            return {"local": P, "q": q, "face": face, "uv": uv}
        face, q, uv = self._far(P, limit)
        return {"local": P, "q": q, "face": face, "uv": uv}

    def outward_normals(self, points: NDArray) -> NDArray:
        """Outward unit normals of the triangles closest to (N, 3) points (mesh frame)."""
        return self.face_normals[self.closest(points)["face"]] * self._flip

    def exact_feet(self, X: NDArray, q: NDArray, face: NDArray) -> tuple[NDArray, NDArray]:
        """Closest points ``q`` (mesh frame) on the triangles ``face`` (of the split mesh) and their
        normals, moved onto a STEP part's exact surfaces where those hold."""
        normals = self.face_normals[face]
        if self._exact is None:
            return q, normals
        from scanqc.registration.cad.exact import exact_feet

        brep, ok, margin = self._exact
        return exact_feet(np.asarray(X, dtype=np.float64), q, normals, self.face_of[face], brep, ok, margin)

    def _hierarchy(self):
        """scanqc.registration.kernels.bvh.TriangleTree of the (local, split) triangles, built when first needed."""
        if self._tree is None:
            from scanqc.registration.kernels.bvh import TriangleTree

            self._tree = TriangleTree(self._V[self._F])
        return self._tree

    def _far(self, P: NDArray, within: float = np.inf):
        """The hierarchy's answer for local points: face or -1 (nothing within ``within``), closest points,
        barycentric (u, v)."""
        face, q, W = self._hierarchy().nearest(P, within)
        return face, q, W[:, 1:]

    def signed_distance(self, points: NDArray, *, parity_check: bool = True, closest: bool = True) -> DeviationField:
        """Signed distances of (N, 3) points (mesh frame), with the sign checks described above.
        Near the surface one compiled pass writes every result in place (nearest triangle, sign, closest
        point); the points it leaves (nothing within the grid's radius) and the ray-parity checks go
        in chunks of ``CHUNK`` points, so no working array spans the whole scan. ``closest=False``:
        the closest points are not kept (the field's ``closest`` is None; 24 bytes a point less), unless
        a STEP part's exact surfaces need them."""
        t0 = time.perf_counter()
        P = np.asarray(points, dtype=np.float64)
        n = len(P)
        keep = closest or self._exact is not None
        signed, face = np.empty(n), np.empty(n, FACE_INDEX)
        closest = np.empty((n, 3)) if keep else None
        uncertain, disagree = np.empty(n, dtype=bool), np.zeros(n, dtype=bool)
        rest = (
            np.arange(n)
            if self._grid is None
            else self._near(P, parity_check, signed, closest, face, uncertain, disagree)
        )
        for s in range(0, len(rest), CHUNK):
            k = rest[s : s + CHUNK]
            out = np.empty(len(k)), np.empty((len(k), 3)), np.empty(len(k), np.int64), np.empty(len(k), bool)
            dis = np.zeros(len(k), dtype=bool)
            self._signed_chunk(P[k], parity_check, *out, dis)
            signed[k], face[k], uncertain[k], disagree[k] = out[0], out[2], out[3], dis
            if keep:
                closest[k] = out[1]
        field = DeviationField(
            signed=signed,
            closest=closest,
            face=face,
            sign_uncertain=uncertain,
            n_parity_disagree=int(disagree.sum()),
            time_s=time.perf_counter() - t0,
        )
        if self._exact is not None:  # to the exact surfaces of a STEP part, not its chords
            from scanqc.registration.cad.exact import correct

            field, _ = correct(field, P, *self._exact)
            field = replace(field, time_s=time.perf_counter() - t0)
        return field

    def _sign_args(self) -> tuple:
        return (
            self._F,
            self.face_normals,
            self._edge_pn,
            self._edge_boundary,
            self._vertex_pn,
            self._vertex_boundary,
            float(self._flip),
            self._tiny,
            1e-5,
        )

    def _near(self, P, parity_check, signed, closest, face, uncertain, disagree) -> NDArray:
        """The grid's one pass over every point, then its sign checks; returns the points it left."""
        feature = np.zeros(len(P), dtype=bool)
        mapped = self.check.winding_consistent  # (else the orientation check below needs the split mesh's faces)
        self._grid.measure(
            P,
            self.origin,
            self._sign_args(),
            (signed, closest, face, uncertain, feature),
            face_map=self._face_of_index if mapped else None,
        )
        rest = np.flatnonzero(face < 0)
        feature[rest] = False  # not measured here: the chunked path checks those
        if parity_check and self.check.watertight:
            sub = np.flatnonzero(feature & (signed != 0.0))  # (signed is 0 exactly where the distance is tiny)
            for s in range(0, len(sub), CHUNK):
                k = sub[s : s + CHUNK]
                occ = self._occupied(P[k] - self.origin)
                disagree[k[occ != (signed[k] < 0)]] = True
            uncertain |= disagree
        if not mapped:
            near = face >= 0
            uncertain[near] |= ~self._consistent_face(face[near])
            face[near] = self.face_of[face[near]]
        return rest

    def _signed_chunk(
        self, points: NDArray, parity_check: bool, signed, closest, face_out, uncertain, disagree
    ) -> None:
        """One chunk of :meth:`signed_distance`, written into the given slices of its arrays."""
        from scanqc.registration.kernels.nearest import signs

        c = self.closest(points)
        P, q, face, uv = c["local"], c["q"], c["face"], c["uv"]
        face = face.astype(np.int64, copy=False)
        d, sg, unc, feature = signs(
            P,
            np.ascontiguousarray(q, dtype=np.float64),
            face,
            np.ascontiguousarray(uv[:, 0], dtype=np.float64),
            np.ascontiguousarray(uv[:, 1], dtype=np.float64),
            *self._sign_args(),
        )
        if parity_check and self.check.watertight:
            # a face-interior closest point's sign is the face normal's, exactly; where the closest
            # feature is an edge or a vertex, cross-check with ray parity (3 rays, majority)
            sub = np.flatnonzero(feature & (d > self._tiny))
            if len(sub):
                occ = self._occupied(P[sub])
                disagree[sub[occ != (sg[sub] < 0)]] = True  # signed already follows the outward normal
            unc |= disagree
        if not self.check.winding_consistent:
            unc |= ~self._consistent_face(face)
        signed[:], uncertain[:] = sg, unc
        np.add(q, self.origin, out=closest)
        face_out[:] = self.face_of[face]

    def _consistent_face(self, face: NDArray) -> NDArray:
        """Faces none of whose edges is shared with a face of opposite orientation."""
        if not hasattr(self, "_face_ok"):
            F = self._F
            directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
            _, inv, cnt = np.unique(
                directed[:, 0] * np.int64(len(self._V)) + directed[:, 1], return_inverse=True, return_counts=True
            )
            bad_edge = (cnt[inv.reshape(-1)] > 1).reshape(3, -1).T
            self._face_ok = ~bad_edge.any(axis=1)
        return self._face_ok[face]


@dataclass(frozen=True, eq=False)
class DeviationField:
    """Per-point results, in the order of the query points.

    signed : (N,) signed distance (positive outside) in mesh units (0 within 1e-9 of the mesh's diagonal)
    distance : (N,) unsigned distance, |signed| (computed when first asked for: not kept beside it)
    closest : (N, 3) closest surface points (None when not asked for: Surface.signed_distance(closest=False))
    face : (N,) int32 index of the closest triangle (of the input mesh)
    sign_uncertain : (N,) bool, sign not trustworthy (open boundary, tangent offset, parity disagreement)
    """

    signed: NDArray[np.float64]
    closest: NDArray[np.float64] | None
    face: NDArray[np.int32]
    sign_uncertain: NDArray[np.bool_]
    n_parity_disagree: int = 0
    time_s: float = 0.0

    @cached_property
    def distance(self) -> NDArray[np.float64]:
        return np.abs(self.signed)


CHUNK = 1 << 18  # points measured at a time by Surface.signed_distance
FACE_INDEX = np.int32  # a deviation field's triangle indices (40 MB less than int64 at ten million points)
