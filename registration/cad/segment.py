"""A triangle mesh (STL, OBJ, ...) segmented into planes, cylinders, cones and spheres, so that a
CAD without a B-rep still has features to measure.

Triangles are joined into regions by their adjacency: first near-coplanar neighbours (normals
within 1 degree) whose region is then fitted by a plane; what is not flat is joined across smooth
edges (neighbours' normals within ``smooth_deg``) and each region is fitted by a cylinder, a cone
and a sphere (least squares on its vertices, started from the normals: a cylinder's axis is
normal to all its normals, a cone's makes the same angle with all of them), keeping the best fit
whose RMS is within ``tol`` (1e-4 of the part's size by default); anything else is freeform. The
result has the shape of a STEP part's :class:`~scanqc.registration.cad.brep.BRep` (one "face" per region,
numbered by area, largest first) without PMI.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cad.brep import BRep, BRepFace
from scanqc.registration.fit import lsq as fits


def _adjacent(F: NDArray) -> NDArray:
    """(K, 2) pairs of triangles sharing an edge."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    tri = np.tile(np.arange(len(F)), 3)
    key = e[:, 0] * np.int64(F.max() + 1) + e[:, 1]
    order = np.argsort(key, kind="stable")
    k, t = key[order], tri[order]
    same = np.flatnonzero(k[1:] == k[:-1])
    return np.column_stack([t[same], t[same + 1]])


def _components(n: int, pairs: NDArray) -> NDArray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _curved(P: NDArray, N: NDArray, tol: float):
    """(kind, params, rms) of the best of cylinder, cone and sphere fitted to a smooth region."""
    c = P.mean(0)
    cands = []
    w, V = np.linalg.eigh(N.T @ N)
    axis = V[:, 0]  # normal to every normal: a cylinder's axis
    try:
        r0 = float(np.median(fits.axis_distance(P, c, axis)))
        f = fits.fit_cylinder(P, c, axis, 2 * r0)
        cands.append(("cylinder", f))
    except (np.linalg.LinAlgError, ValueError):
        pass
    Nc = N - N.mean(0)
    a = np.linalg.eigh(Nc.T @ Nc)[1][:, 0]  # the same angle with every normal: a cone's axis
    s = float(np.clip(np.mean(N @ a), -0.999, 0.999))
    if 0.05 < abs(s) < 0.95:
        try:
            d = a if s < 0 else -a  # normals of a cone lean away from its apex
            h = (P - c) @ d
            rho = np.mean(fits.axis_distance(P, c, d))
            half = np.arcsin(abs(s))
            apex = c - d * (rho / np.tan(half) - np.mean(h))
            cands.append(("cone", fits.fit_cone(P, apex, d, half)))
        except (np.linalg.LinAlgError, ValueError):
            pass
    try:
        cands.append(("sphere", fits.fit_sphere(P, c - N.mean(0) * np.mean(np.linalg.norm(P - c, axis=1)), 1.0)))
    except (np.linalg.LinAlgError, ValueError):
        pass
    good = [
        (k, f) for k, f in cands if f.sigma <= tol and np.all(np.isfinite(f.residuals)) and _normals_agree(k, f, P, N)
    ]
    if not good:
        return "freeform", {}, None
    kind, f = min(good, key=lambda kf: kf[1].sigma)
    return kind, f.params, f


def _normals_agree(kind: str, f, P: NDArray, N: NDArray, *, max_deg: float = 15.0) -> bool:
    """The primitive's own normals at the vertices agree with the mesh's: a cylinder's vertices lie
    on its two rims, which a sphere also passes through; only the normals tell them apart."""
    p = f.params
    if kind == "sphere":
        m = P - p["center"]
    else:
        base = p["axis_point"] if kind == "cylinder" else p["apex"]
        d = p["axis_dir"]
        w = P - base
        radial = w - np.outer(w @ d, d)
        radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-300)
        m = radial if kind == "cylinder" else radial * np.cos(p["half_angle"]) - d * np.sin(p["half_angle"])
    m = m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
    return bool(np.median(np.abs(np.einsum("ij,ij->i", m, N))) >= np.cos(np.radians(max_deg)))


def _params(kind: str, f, P: NDArray, N: NDArray) -> tuple[dict, bool]:
    """BRepFace parameters and whether the surface's own normal points out of the material."""
    p = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else float(v)) for k, v in f.params.items()}
    if kind == "cylinder":
        w = P - f.params["axis_point"]
        radial = w - np.outer(w @ f.params["axis_dir"], f.params["axis_dir"])
        return p, bool(np.mean(np.einsum("ij,ij->i", radial, N)) > 0)  # normals away from the axis: a shaft
    if kind == "sphere":
        return p, bool(np.mean(np.einsum("ij,ij->i", P - f.params["center"], N)) > 0)
    return p, True


def _region(kind_params, tri):
    kind, params, outward = kind_params
    return kind, params, outward, tri


def _fit_region(V, F, N, area, tri, tol):
    """(kind, params, outward) of one smooth region: a plane, else the best curved primitive."""
    vid = np.unique(F[tri])
    if len(vid) < 3:
        return "freeform", {}, True
    f = fits.fit_plane(V[vid], normal_hint=(N[tri] * area[tri, None]).sum(0))
    if f.sigma <= tol and np.ptp(f.residuals) <= 4 * tol:
        return "plane", {"point": f.params["point"].tolist(), "normal": f.params["normal"].tolist()}, True
    if len(vid) < 8:
        return "freeform", {}, True
    vn = np.zeros((len(V), 3))
    np.add.at(vn, F[tri].ravel(), np.repeat(N[tri] * area[tri, None], 3, axis=0))
    Pn = vn[vid] / np.maximum(np.linalg.norm(vn[vid], axis=1, keepdims=True), 1e-300)
    kind, _, fc = _curved(V[vid], Pn, tol)
    if fc is None:
        return "freeform", {}, True
    params, outward = _params(kind, fc, V[vid], Pn)
    return kind, params, outward


def _split(V, F, N, area, tri, pairs, cosang, tol, smooth_deg):
    """A smooth region no primitive fits (a plane running into a tangent fillet): its large
    near-coplanar patches as planes, the rest regrouped and fitted again (once)."""
    inside = np.zeros(len(F), bool)
    inside[tri] = True
    local = pairs[inside[pairs[:, 0]] & inside[pairs[:, 1]]]
    lc = cosang[inside[pairs[:, 0]] & inside[pairs[:, 1]]]
    flat = _components(len(F), local[lc > np.cos(np.radians(1.0))])
    out, left = [], np.zeros(len(F), bool)
    total = float(area[tri].sum())
    for comp in np.unique(flat[tri]):
        sub = tri[flat[tri] == comp]
        got = _fit_region(V, F, N, area, sub, tol) if area[sub].sum() >= 0.02 * total else ("freeform", {}, True)
        if got[0] == "plane":
            out.append(_region(got, sub))
        else:
            left[sub] = True
    keep = left[local[:, 0]] & left[local[:, 1]] & (lc > np.cos(np.radians(smooth_deg)))
    rest = local[keep]
    comps = _components(len(F), rest)
    for comp in np.unique(comps[left]):
        sub = np.flatnonzero((comps == comp) & left)
        out.append(_region(_fit_region(V, F, N, area, sub, tol), sub))
    return out


def looks_like_cad(mesh, *, share: float = 0.3) -> bool:
    """Whether a mesh is a CAD tessellation (flat faces, faceted cylinders: many neighbouring
    triangles coplanar) rather than a scanned or organic surface, where primitives mean nothing
    (a tessellated CAD part: 0.44-0.52 of its neighbours within 1 degree; the Stanford bunny 0.10-0.17)."""
    F, V = mesh.faces, mesh.vertices
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    pairs = _adjacent(F)
    return (
        bool(len(pairs))
        and float(np.mean(np.einsum("ij,ij->i", N[pairs[:, 0]], N[pairs[:, 1]]) > np.cos(np.radians(1.0)))) >= share
    )


def segment(mesh, *, tol: float | None = None, smooth_deg: float = 25.0) -> BRep:
    V, F = mesh.vertices, mesh.faces
    size = float(np.linalg.norm(np.ptp(V, axis=0))) or 1.0
    tol = 1e-4 * size if tol is None else tol
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * np.linalg.norm(n, axis=1)
    N = n / np.maximum(2 * area, 1e-300)[:, None]
    pairs = _adjacent(F)
    cosang = np.einsum("ij,ij->i", N[pairs[:, 0]], N[pairs[:, 1]])
    comps = _components(len(F), pairs[cosang > np.cos(np.radians(smooth_deg))])
    regions = []
    for comp in np.unique(comps):
        tri = np.flatnonzero(comps == comp)
        got = _fit_region(V, F, N, area, tri, tol)
        regions += (
            [_region(got, tri)]
            if got[0] != "freeform" or len(tri) < 8
            else _split(V, F, N, area, tri, pairs, cosang, tol, smooth_deg)
        )
    tiny = 1e-5 * float(area.sum())  # a sliver is no feature to measure
    regions = [r if area[r[3]].sum() >= tiny else ("freeform", {}, True, r[3]) for r in regions]
    regions.sort(key=lambda r: -float(area[r[3]].sum()))
    tf = np.zeros(len(F), np.int64)
    faces = []
    for i, (kind, params, outward, tri) in enumerate(regions, start=1):
        tf[tri] = i
        faces.append(BRepFace(index=i, kind=kind, params=params, area=float(area[tri].sum()), outward=outward))
    return BRep(
        faces=tuple(faces),
        triangle_face=tf,
        units=mesh.units or "",
        notes=(
            "features from a segmentation of the mesh into planes, cylinders, cones and spheres (no B-rep, no "
            "PMI: nothing is judged against a drawing)",
        ),
    )
