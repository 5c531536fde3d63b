"""Synthetic scans of B-rep parts with known errors, for the feature tests and bench/features.py.

Points are sampled uniformly on the part's tessellation, then put exactly on each face's nominal
surface (plane, cylinder, sphere, cone: no chord error), then the chosen faces get their error:
``enlarge`` (face ids, diameter change), ``move`` (face ids, vector), ``tilt`` (face id, angle in
radians about an in-plane axis through the face's centroid), ``bump`` (face id, height, radius: a
smooth bump at the face's centroid), ``bow`` (face ids, sagitta, direction: the faces bent as one along
their longest extent, a cylinder along its axis, the middle displaced by the sagitta along the direction
and the ends not at all: a parabola). Gaussian noise last.
"""

from __future__ import annotations

import numpy as np


def _snap(P, face):
    p = {k: np.asarray(v, float) if isinstance(v, list) else v for k, v in face.params.items()}
    if face.kind == "plane":
        return P - np.outer((P - p["point"]) @ p["normal"], p["normal"])
    if face.kind == "cylinder":
        w = P - p["axis_point"]
        h = w @ p["axis_dir"]
        radial = w - np.outer(h, p["axis_dir"])
        return (
            p["axis_point"]
            + np.outer(h, p["axis_dir"])
            + radial / np.linalg.norm(radial, axis=1)[:, None] * p["diameter"] / 2
        )
    if face.kind == "sphere":
        w = P - p["center"]
        return p["center"] + w / np.linalg.norm(w, axis=1)[:, None] * p["diameter"] / 2
    return P


def sample(mesh, n: int, *, noise: float = 0.002, errors: dict | None = None, seed: int = 0):
    """(points, face id per point) of a synthetic scan (CAD frame)."""
    rng = np.random.default_rng(seed)
    V, F, brep = mesh.vertices, mesh.faces, mesh.brep
    A = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    tri = rng.choice(len(F), n, p=A / A.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    P = V[F[tri, 0]] * (1 - s)[:, None] + V[F[tri, 1]] * (s * (1 - r2))[:, None] + V[F[tri, 2]] * (s * r2)[:, None]
    fid = brep.triangle_face[tri]
    for f in brep.faces:
        sel = fid == f.index
        if sel.any():
            P[sel] = _snap(P[sel], f)
    errors = errors or {}
    for faces, dd in errors.get("enlarge", []):
        for fi in faces:
            f = brep.face(fi)
            sel = fid == fi
            w = P[sel] - f.params["axis_point"]
            d = np.asarray(f.params["axis_dir"])
            radial = w - np.outer(w @ d, d)
            P[sel] += radial / np.linalg.norm(radial, axis=1)[:, None] * dd / 2
    for faces, vec in errors.get("move", []):
        P[np.isin(fid, faces)] += np.asarray(vec, float)
    for fi, angle in errors.get("tilt", []):
        f = brep.face(fi)
        sel = fid == fi
        n = np.asarray(f.params["normal"], float)
        c = P[sel].mean(0)
        axis = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        lever = (P[sel] - c) @ np.cross(axis, n)
        P[sel] += np.outer(lever * np.tan(angle), n)
    for fi, height, radius in errors.get("bump", []):
        f = brep.face(fi)
        sel = fid == fi
        n = np.asarray(f.params["normal"], float) * (1 if f.outward else -1)
        c = P[sel][np.argmin(np.sum((P[sel] - P[sel].mean(0)) ** 2, axis=1))]  # the face's point nearest its centroid
        r2 = np.sum((P[sel] - c) ** 2, axis=1)
        P[sel] += np.outer(height * np.exp(-r2 / (2 * radius**2)), n)
    for faces, sagitta, direction in errors.get("bow", []):
        _bow(P, np.isin(fid, faces), brep.face(faces[0]), sagitta, np.asarray(direction, float))
    return P + rng.normal(0, noise, P.shape), fid


def _bow(P, sel, face, sagitta: float, direction) -> None:
    if face.kind == "cylinder":
        along = np.asarray(face.params["axis_dir"], float)
    else:
        Q = P[sel] - P[sel].mean(0)
        along = np.linalg.svd(Q - np.outer(Q @ direction, direction), full_matrices=False)[2][0]
    t = P[sel] @ along
    s = 2 * (t - (t.min() + t.max()) / 2) / np.ptp(t)
    P[sel] += np.outer(sagitta * (1 - s**2), direction / np.linalg.norm(direction))
