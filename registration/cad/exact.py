"""Deviations to a STEP part's exact surfaces rather than to its tessellation.

A tessellation's chords cut inside convex surfaces and outside concave ones by up to the
mesher's deflection (tens of micrometres on a metre-sized part), which would show in every
deviation and bias the best fit. Where the closest triangle of a point belongs to an analytic
face (plane, cylinder, cone, sphere, torus), its signed distance is recomputed to that face's
exact surface: the offset along the surface's outward normal at the foot point. The exact value
replaces the mesh's only where the two agree to within the tessellation's chord error (plus a
margin); near a face's trimming edge, where the extended surface is not the face, the mesh's
value stays. Freeform faces keep the mesh's distance.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

ANALYTIC = ("plane", "cylinder", "cone", "sphere", "torus")


def _unit(v) -> NDArray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _axial(X: NDArray, point, direction) -> tuple[NDArray, NDArray, NDArray]:
    """Heights along an axis, radial distances from it and the radial unit vectors."""
    d = _unit(direction)
    w = X - np.asarray(point, dtype=np.float64)
    h = w @ d
    radial = w - np.outer(h, d)
    rho = np.linalg.norm(radial, axis=1)
    return h, rho, radial / np.maximum(rho, 1e-300)[:, None]


def _offset(kind: str, p: dict, X: NDArray) -> tuple[NDArray, NDArray]:
    """Signed offsets of ``X`` from a surface along its own normal (OpenCascade's sense: away from
    a cylinder's, cone's or sphere's axis or centre, out of a torus's tube) and that unit normal."""
    if kind == "plane":
        n = _unit(p["normal"])
        return (X - np.asarray(p["point"], float)) @ n, np.broadcast_to(n, X.shape)
    if kind == "cylinder":
        _, rho, e = _axial(X, p["axis_point"], p["axis_dir"])
        return rho - p["diameter"] / 2.0, e
    if kind == "sphere":
        w = X - np.asarray(p["center"], float)
        r = np.linalg.norm(w, axis=1)
        return r - p["diameter"] / 2.0, w / np.maximum(r, 1e-300)[:, None]
    if kind == "cone":
        d = _unit(p["axis_dir"])
        h, rho, e = _axial(X, p["ref_point"], d)
        a, r0 = p.get("semi_angle", p["half_angle"]), p["ref_diameter"] / 2.0
        # the generatrix: radius r0 + h tan(a); the normal leans back along the axis by a
        n = np.cos(a) * e - np.sin(a) * d
        return (rho - r0) * np.cos(a) - h * np.sin(a), n
    if kind == "torus":
        d = _unit(p["axis_dir"])
        h, rho, e = _axial(X, p["center"], d)
        t = np.column_stack([rho - p["major_diameter"] / 2.0, h])
        r = np.linalg.norm(t, axis=1)
        n = (t[:, :1] * e + t[:, 1:] * d) / np.maximum(r, 1e-300)[:, None]
        return r - p["minor_diameter"] / 2.0, n
    raise ValueError(kind)


def exact_offsets(brep, face_ids: NDArray, X: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Per point (its B-rep face id, 1-based): the signed distance to that face's exact surface,
    positive out of the material, the outward unit normal at the foot, and whether the face is
    analytic (elsewhere the values are NaN)."""
    X = np.asarray(X, dtype=np.float64)
    signed = np.full(len(X), np.nan)
    normal = np.full((len(X), 3), np.nan)
    order = np.argsort(face_ids, kind="stable")
    ids = face_ids[order]
    cuts = np.flatnonzero(np.diff(ids)) + 1
    for idx in np.split(order, cuts):
        if not len(idx):
            continue
        f = brep.face(int(face_ids[idx[0]]))
        if f.kind not in ANALYTIC:
            continue
        s, n = _offset(f.kind, f.params, X[idx])
        sense = 1.0 if f.outward else -1.0
        signed[idx], normal[idx] = sense * s, sense * n
    return signed, normal, np.isfinite(signed)


def agreeing_triangles(brep, V: NDArray, F: NDArray, margin: float) -> NDArray:
    """Per triangle: True where its face's exact surface and outward sense agree with it (a probe
    just outside the triangle reads that offset, within the chord error), so a surface read wrongly,
    a sense flipped or a cone's apex region is never used."""
    tf = brep.triangle_face
    if len(F) == 0 or len(tf) != len(F):
        return np.zeros(len(F), dtype=bool)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    good = np.linalg.norm(n, axis=1) > 0
    n = n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    limit = 1.5 * brep.deflection + margin
    probe = max(10.0 * limit, 1e-12)
    s, _, analytic = exact_offsets(brep, tf, V[F].mean(axis=1) + probe * n)
    with np.errstate(invalid="ignore"):
        return good & analytic & (np.abs(s - probe) <= limit)


def correct(field, X: NDArray, brep, agreeing: NDArray, margin: float):
    """The deviation field with each point's distance taken to its face's exact surface (closest
    triangles in ``agreeing`` only) where that agrees with the mesh's within the tessellation's chord error plus
    ``margin``; also returns how many points were corrected."""
    if brep is None or len(X) == 0 or not agreeing.any():
        return field, 0
    tri = np.clip(field.face, 0, len(agreeing) - 1)
    signed, normal, analytic = exact_offsets(brep, brep.triangle_face[tri], X)
    analytic &= agreeing[tri]
    limit = 1.5 * float(getattr(brep, "deflection", 0.0)) + margin
    with np.errstate(invalid="ignore"):
        use = analytic & (np.abs(signed - field.signed) <= limit)
    if not use.any():
        return field, 0
    s = field.signed.copy()
    s[use] = signed[use]
    closest = field.closest.copy()
    closest[use] = X[use] - s[use, None] * normal[use]
    return replace(field, signed=s, closest=closest), int(use.sum())


def exact_feet(X: NDArray, q: NDArray, normals: NDArray, tri: NDArray, brep, agreeing: NDArray, margin: float):
    """Closest points and normals on the exact surfaces for the points ``X`` whose closest points
    on the mesh are ``q`` on the triangles ``tri`` (the rest kept): the best fit's pairs then see
    the designed surfaces, not their chords."""
    if len(X) == 0 or not agreeing.any():
        return q, normals
    t = np.clip(tri, 0, len(agreeing) - 1)
    signed, normal, analytic = exact_offsets(brep, brep.triangle_face[t], X)
    limit = 1.5 * float(brep.deflection) + margin
    with np.errstate(invalid="ignore"):
        use = analytic & agreeing[t] & (np.abs(np.abs(signed) - np.linalg.norm(X - q, axis=1)) <= limit)
    q, normals = q.copy(), np.array(normals, dtype=np.float64, copy=True)
    q[use] = X[use] - signed[use, None] * normal[use]
    normals[use] = normal[use]
    return q, normals
