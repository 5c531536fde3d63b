"""Datum reference frames (ASME Y14.5): simulated datums from the scan, and the frame they fix.

A datum feature's simulated datum: a plane feature gives the plane that touches its high points
(least-squares orientation moved out to the outermost point: the contacting plane of a surface
plate), a cylinder gives its least-squares axis, a pair of opposed parallel planes their centre
plane, point targets on faces facing one way: three or more the plane through the scan's contacts at them,
two the plane through their line along the faces' normal, one the contact point (fixing the origin along
the normal there). The frame is built in
precedence order: the primary fixes three degrees of freedom (a plane: its normal and offset; an
axis: its direction and two offsets), the secondary what it can of the rest (a plane: the
rotation about the primary normal and one offset; an axis: two offsets), the tertiary the last.
Freedoms no datum fixes keep the best fit's pose (the scan is already best-fitted to the CAD).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.fit import lsq as fits


@dataclass(frozen=True)
class DatumGeom:
    kind: str  # "plane" or "axis"
    point: NDArray
    direction: NDArray


def _perp(v: NDArray, z: NDArray) -> NDArray | None:
    w = v - (v @ z) * z
    n = np.linalg.norm(w)
    return None if n < 1e-9 else w / n


def frame(
    geoms: list[DatumGeom], fallback: tuple[NDArray, NDArray] | None = None
) -> tuple[NDArray, NDArray, list[str]]:
    """Axes (columns x, y, z) and origin fixed by the datums in precedence order; what they leave
    free comes from ``fallback`` (R, origin) and is named in the returned list."""
    z = x = None
    origin = None
    fixed: list[NDArray] = []  # directions along which the origin is fixed

    def put(p, along):
        nonlocal origin
        for a in along:
            a = a - sum((a @ f) * f for f in fixed)
            n = np.linalg.norm(a)
            if n < 1e-9:
                continue
            a = a / n
            origin = origin + ((p - origin) @ a) * a
            fixed.append(a)

    for g in geoms:
        d = g.direction / np.linalg.norm(g.direction)
        if origin is None:
            origin = g.point.astype(float).copy()
            fixed = []
        if g.kind == "point":  # one target: the origin along the surface's normal there, no rotation
            if z is not None:
                put(g.point, [d])
            continue
        if z is None:
            z = d
            put(g.point, [d] if g.kind == "plane" else list(_basis2(d)))
            continue
        if g.kind == "plane":
            if x is None and _perp(d, z) is not None:
                x = _perp(d, z)
            put(g.point, [d])
        elif len(fixed) >= 3:  # the origin is set: a further axis clocks the frame about the primary
            if x is None:
                x = _perp(g.point - origin, z)
        else:
            put(g.point, list(_basis2(d)))
    free = []
    Rf, of = fallback if fallback is not None else (np.eye(3), np.zeros(3))
    if z is None:
        return Rf, of, ["all (no datum could be set up)"]
    if x is None:
        x = _perp(Rf[:, 0], z)
        if x is None:
            x = _perp(Rf[:, 1], z)
        free.append("rotation about the primary datum")
    for a in np.eye(3):
        if len(fixed) >= 3:
            break
        a = a - sum((a @ f) * f for f in fixed)
        if np.linalg.norm(a) > 1e-6:
            a /= np.linalg.norm(a)
            origin = origin + ((of - origin) @ a) * a
            fixed.append(a)
            free.append("a translation")
    y = np.cross(z, x)
    return np.column_stack([x, y, z]), origin, free


def _basis2(d: NDArray) -> tuple[NDArray, NDArray]:
    return fits._basis(d)


def align_transform(nominal: tuple[NDArray, NDArray], measured: tuple[NDArray, NDArray]) -> NDArray:
    """4 x 4 that moves the measured frame onto the nominal one (points of the scan, CAD frame)."""
    Rn, on = nominal
    Rm, om = measured
    R = Rn @ Rm.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = on - R @ om
    return T


def simulate(kind: str, P: NDArray, nominal: dict) -> tuple[DatumGeom | None, float]:
    """The simulated datum of a scanned datum feature (and the standard uncertainty of its
    location), or None when the feature's kind cannot be a datum here."""
    if kind == "plane":
        f = fits.fit_plane(P, normal_hint=nominal["normal"])
        n = f.params["normal"]
        high = float(np.max((P - f.params["point"]) @ n))
        return DatumGeom("plane", f.params["point"] + high * n, n), f.u["location"]
    if kind == "cylinder":
        f = fits.fit_cylinder(P, nominal["axis_point"], nominal["axis_dir"], nominal["diameter"])
        return DatumGeom("axis", f.params["axis_point"], f.params["axis_dir"]), f.u["location"]
    return None, 0.0


def nominal_geom(kind: str, nominal: dict) -> DatumGeom | None:
    if kind == "plane":
        return DatumGeom("plane", np.asarray(nominal["point"], float), np.asarray(nominal["normal"], float))
    if kind == "cylinder":
        return DatumGeom("axis", np.asarray(nominal["axis_point"], float), np.asarray(nominal["axis_dir"], float))
    return None


CONTACT_POINTS = 12  # scan points a target's contact is taken from


def target_contacts(targets: NDArray, X: NDArray, radius: float) -> tuple[NDArray | None, float]:
    """The scan's contact point at each target and their standard uncertainty. A target's contact is the
    target moved onto the plane fitted to its CONTACT_POINTS nearest scan points (where a gauge pin at the
    target would touch the scanned surface; a mean of points around it would shift along the surface where
    they lie to one side); (None, 0) when those points reach farther than ``radius`` from any target."""
    from scipy.spatial import cKDTree

    T = np.asarray(targets, float)
    box = np.zeros(len(X), dtype=bool)  # the points within a box of the radius first: no tree over the whole scan
    for t in T:
        box |= np.all(np.abs(X - t) <= radius, axis=1)
    close = np.flatnonzero(box)
    if len(close) < CONTACT_POINTS:
        return None, 0.0
    d, idx = cKDTree(X[close]).query(T, k=CONTACT_POINTS)  # within the radius, the same as over the whole scan
    if not np.all(d[:, -1] <= radius):
        return None, 0.0
    contacts, us = [], []
    for t, near in zip(T, idx):
        f = fits.fit_plane(X[close[near]])
        n = f.params["normal"]
        contacts.append(t - ((t - f.params["point"]) @ n) * n)
        us.append(f.sigma / np.sqrt(CONTACT_POINTS))
    return np.array(contacts), float(np.mean(us))


def target_datum(
    targets: NDArray, normal: NDArray, X: NDArray, radius: float, offsets: NDArray | None = None
) -> tuple[DatumGeom, DatumGeom | None, float]:
    """Nominal and simulated datums of a datum set up by point targets, ``normal`` its direction: three or
    more points give the plane through them, two the plane through their line closest to that normal, one a
    point datum along it. The points are the targets (nominal) and the scan's contacts at them (simulated),
    each moved by its row of ``offsets`` (targets on two opposed faces: onto the centre plane, so that the
    datum is the plane centred between the contacts); the simulated datum is None when the scan has too
    few points at a target."""
    T = np.asarray(targets, float)
    off = np.zeros_like(T) if offsets is None else np.asarray(offsets, float)
    n0 = np.asarray(normal, float) / np.linalg.norm(normal)

    # what the nominal points span decides the datum's kind, for the contacts too: a plane, a line (targets
    # in pairs across opposed faces meet on the centre plane in a line), a point
    sv = np.linalg.svd(T + off - (T + off).mean(0), compute_uv=False) if len(T) > 1 else np.zeros(3)
    kind = "plane" if sv[1] > 1e-6 * sv[0] else "line" if sv[0] > 0 else "point"

    def geom(A):
        c = A.mean(0)
        if kind == "plane":
            f = fits.fit_plane(A, normal_hint=n0)
            return DatumGeom("plane", f.params["point"], f.params["normal"])
        if kind == "line":
            line = np.linalg.svd(A - c)[2][0]
            return DatumGeom("plane", c, _perp(n0, line) if _perp(n0, line) is not None else n0)
        return DatumGeom("point", c, n0)

    contacts, u = target_contacts(T, X, radius)
    return geom(T + off), (None if contacts is None else geom(contacts + off)), u
