"""Features of a B-rep part measured on a scan: faces grouped into features, scan points assigned
to them, each feature fitted by least squares and its form taken by minimum zone.

A feature is a set of adjacent faces on one surface (a bore split into two half-cylinders is one
bore). A scan point belongs to the face of its closest CAD triangle when its deviation is within
the assignment band and it lies farther than ``margin`` from any edge between two features (edge
breaks, fillets and the neighbour's points stay out of the fit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit import lsq as fits
from scanqc.registration.fit import zone

MIN_POINTS = {"plane": 10, "cylinder": 20, "sphere": 15, "cone": 25, "torus": 30, "freeform": 10}


@dataclass(frozen=True, eq=False)
class Feature:
    id: str
    kind: str
    faces: tuple[int, ...]
    nominal: dict
    points: NDArray[np.int64]  # indices of the scan points assigned to it
    fit: fits.Fit | None = None
    form: float | None = None
    form_u: float | None = None
    reason: str = ""

    @property
    def measured(self) -> dict | None:
        return None if self.fit is None else self.fit.params


def _same_surface(a, b, size: float) -> bool:
    if a.kind != b.kind or a.kind in ("freeform", "torus"):
        return False
    pa, pb, tol = a.params, b.params, 1e-6 * size
    if a.kind == "plane":
        n1, n2 = np.array(pa["normal"]), np.array(pb["normal"])
        return abs(abs(n1 @ n2) - 1) < 1e-9 and abs((np.array(pb["point"]) - pa["point"]) @ n1) < tol
    if a.kind in ("cylinder", "cone"):
        d1, d2 = np.array(pa["axis_dir"]), np.array(pb["axis_dir"])
        if abs(abs(d1 @ d2) - 1) > 1e-9:
            return False
        p1 = np.array(pa["axis_point" if a.kind == "cylinder" else "apex"])
        p2 = np.array(pb["axis_point" if a.kind == "cylinder" else "apex"])
        if fits.axis_distance(p2[None], p1, d1)[0] > tol:
            return False
        if a.kind == "cone":
            return np.linalg.norm(p1 - p2) < tol and abs(pa["half_angle"] - pb["half_angle"]) < 1e-9
        return abs(pa["diameter"] - pb["diameter"]) < tol
    return np.linalg.norm(np.array(pa["center"]) - pb["center"]) < tol and abs(pa["diameter"] - pb["diameter"]) < tol


def face_adjacency(F: NDArray, triangle_face: NDArray) -> set[tuple[int, int]]:
    """Pairs of B-rep faces (i < j) that share a mesh edge."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    owner = np.tile(triangle_face, 3)
    key = e[:, 0] * np.int64(F.max() + 1) + e[:, 1]
    order = np.argsort(key, kind="stable")
    k, o = key[order], owner[order]
    same = np.flatnonzero(k[1:] == k[:-1])
    a, b = o[same], o[same + 1]
    diff = a != b
    return {(int(min(x, y)), int(max(x, y))) for x, y in zip(a[diff], b[diff])}


def group_faces(brep, mesh) -> list[tuple[int, ...]]:
    """Faces merged into features: adjacent faces on the same surface (union-find)."""
    size = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    parent = {f.index: f.index for f in brep.faces}

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in face_adjacency(mesh.faces, brep.triangle_face):
        if _same_surface(brep.face(i), brep.face(j), size):
            parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for f in brep.faces:
        groups.setdefault(root(f.index), []).append(f.index)
    return sorted((tuple(sorted(g)) for g in groups.values()), key=lambda g: g[0])


def nominal_of(brep, mesh, faces: tuple[int, ...], tri: NDArray | None = None) -> tuple[str, dict]:
    """The feature's nominal surface (the first face's), its point taken level with the faces'
    area centroid so that locations are compared where the feature is (``tri``: its triangles)."""
    f0 = brep.face(faces[0])
    tri = np.isin(brep.triangle_face, faces) if tri is None else tri
    V = mesh.vertices[mesh.faces[tri]]
    area = 0.5 * np.linalg.norm(np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0]), axis=1)
    centroid = (V.mean(1) * area[:, None]).sum(0) / max(area.sum(), 1e-300) if len(V) else np.zeros(3)
    p = {k: (np.asarray(v, float) if isinstance(v, list) else v) for k, v in f0.params.items()}
    if f0.kind == "plane":
        n = p["normal"] * (1.0 if f0.outward else -1.0)
        p = {"point": centroid - ((centroid - p["point"]) @ n) * n, "normal": n}
    elif f0.kind == "cylinder":
        d = p["axis_dir"]
        p = {
            "axis_point": p["axis_point"] + ((centroid - p["axis_point"]) @ d) * d,
            "axis_dir": d,
            "diameter": p["diameter"],
            "internal": not getattr(f0, "outward", True),  # a hole: the material lies outside the surface
        }
    elif f0.kind == "cone":
        d = p["axis_dir"] if (centroid - p["apex"]) @ p["axis_dir"] >= 0 else -p["axis_dir"]
        p = {"apex": p["apex"], "axis_dir": d, "half_angle": p["half_angle"]}
    return f0.kind, p


def edge_points(mesh, feature_of_triangle: NDArray, step: float) -> NDArray:
    """Points along the mesh edges between two different features, ``step`` apart."""
    F = mesh.faces
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    owner = np.tile(feature_of_triangle, 3)
    key = e[:, 0] * np.int64(len(mesh.vertices)) + e[:, 1]
    order = np.argsort(key, kind="stable")
    k, o, ee = key[order], owner[order], e[order]
    same = np.flatnonzero((k[1:] == k[:-1]) & (o[1:] != o[:-1]))
    if not len(same):
        return np.zeros((0, 3))
    A, B = mesh.vertices[ee[same, 0]], mesh.vertices[ee[same, 1]]
    n = np.maximum(1, np.ceil(np.linalg.norm(B - A, axis=1) / step)).astype(int)
    rep = np.repeat(np.arange(len(A)), n + 1)
    t = (np.arange(len(rep)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)) / n[rep]  # 0, 1/m, ..., 1 per edge
    return A[rep] + t[:, None] * (B[rep] - A[rep])


def _by_owner(owner: NDArray, idx: NDArray) -> dict:
    order = np.argsort(owner, kind="stable")
    owner, idx = owner[order], idx[order]
    cuts = np.flatnonzero(np.diff(owner)) + 1
    return {int(o[0]): k for o, k in zip(np.split(owner, cuts), np.split(idx, cuts)) if len(o)}


def assign(
    X: NDArray, dev: NDArray, triangle: NDArray, brep, mesh, groups, *, band: float, margin: float
) -> tuple[dict, dict]:
    """Scan point indices per feature (keyed by the feature's first face), and per feature how
    many points away from its edges lie beyond the band (a displaced feature, or another part)."""
    from scipy.spatial import cKDTree

    feature_of_face = np.zeros(len(brep.faces) + 1, np.int64)
    for g in groups:
        feature_of_face[list(g)] = g[0]
    fot = feature_of_face[brep.triangle_face]
    inside = np.ones(len(X), dtype=bool)
    E = edge_points(mesh, fot, max(margin / 4, 1e-12))
    if len(E) and margin > 0:
        d, _ = cKDTree(E).query(X, k=1, distance_upper_bound=margin)
        own = np.minimum(margin, 0.25 * widths(mesh, fot))[fot[triangle]]  # a short hole keeps its middle
        inside = ~np.isfinite(d) | (d >= own)
    near = np.abs(dev) <= band
    keep, far = np.flatnonzero(inside & near), np.flatnonzero(inside & ~near)
    beyond = {o: len(k) for o, k in _by_owner(fot[triangle[far]], far).items()}
    return _by_owner(fot[triangle[keep]], keep), beyond


def widths(mesh, fot: NDArray) -> NDArray:
    """Per feature owner (indexed like ``fot``'s values), its width: twice its area over its boundary's length
    (a strip's width, a short hole's length, half a square's side); the edge margin is kept under a quarter of
    it, so a feature narrower than the margin keeps its middle points."""
    V, F = mesh.vertices, mesh.faces
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    n = int(fot.max()) + 1 if len(fot) else 1
    A = np.bincount(fot, weights=area, minlength=n)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    owner = np.tile(fot, 3)
    key = np.c_[e, owner]
    uniq, counts = np.unique(key, axis=0, return_counts=True)
    edge = uniq[counts == 1]  # an edge of one triangle of its owner: the owner's boundary
    length = np.linalg.norm(V[edge[:, 0]] - V[edge[:, 1]], axis=1)
    perimeter = np.bincount(edge[:, 2], weights=length, minlength=n)
    return np.where(perimeter > 0, 2 * A / np.maximum(perimeter, 1e-300), np.inf)


def low_pass(P: NDArray, residuals: NDArray, directions: NDArray, k: int) -> NDArray:
    """The points moved along their residual directions so that each residual becomes the mean of
    its ``k`` nearest neighbours' (an opt-in low-pass before a form zone, as ISO 12781-2 filters:
    it takes the scanner's noise out of the zone and keeps undulations wider than the k points)."""
    from scipy.spatial import cKDTree

    _, nn = cKDTree(P).query(P, k=min(k, len(P)), workers=-1 if len(P) > 50_000 else 1)  # threads pay off on big faces
    smooth = residuals[nn].mean(axis=1)
    return P - directions * (residuals - smooth)[:, None]


def _radial(P: NDArray, point: NDArray, direction: NDArray | None) -> NDArray:
    w = P - point
    if direction is not None:
        w = w - np.outer(w @ direction, direction)
    return w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)


def measure(kind: str, nominal: dict, P: NDArray, *, form_filter: int = 0) -> tuple[fits.Fit | None, float | None, str]:
    """Least-squares fit from the nominal and the minimum-zone form value (after the low-pass of
    ``form_filter`` nearest points when > 1; the fit itself always uses the points as scanned)."""
    if len(P) < MIN_POINTS.get(kind, 10):
        return None, None, f"{len(P)} scan points on it (at least {MIN_POINTS.get(kind, 10)} needed)"
    k = int(form_filter)
    try:
        if kind == "plane":
            f = fits.fit_plane(P, normal_hint=nominal["normal"])
            n = f.params["normal"]
            Q = low_pass(P, f.residuals, np.broadcast_to(n, P.shape), k) if k > 1 else P
            return f, zone.flatness(Q, n), ""
        if kind == "cylinder":
            f = fits.fit_cylinder(P, nominal["axis_point"], nominal["axis_dir"], nominal["diameter"])
            p, d = f.params["axis_point"], f.params["axis_dir"]
            Q = low_pass(P, f.residuals, _radial(P, p, d), k) if k > 1 else P
            return f, zone.cylindricity(Q, p, d), ""
        if kind == "sphere":
            f = fits.fit_sphere(P, nominal["center"], nominal["diameter"] / 2)
            Q = low_pass(P, f.residuals, _radial(P, f.params["center"], None), k) if k > 1 else P
            return f, zone.sphericity(Q, f.params["center"]), ""
        if kind == "cone":
            f = fits.fit_cone(P, nominal["apex"], nominal["axis_dir"], nominal["half_angle"])
            return f, float(np.ptp(f.residuals)), ""
    except (np.linalg.LinAlgError, ValueError) as e:
        return None, None, f"the fit did not converge ({e})"
    return None, None, f"{kind} surfaces are measured by their deviations only"
