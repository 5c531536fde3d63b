"""RPS alignment (reference point system, as in car bodies and sheet metal): the scan is moved so that
at each reference point the part's surface lies where the CAD says, along that point's direction.

An RPS point is ``"x,y,z"`` (its direction is then the CAD's surface normal there) or
``"x,y,z,dx,dy,dz"`` (a direction of its own: a pin's axis, a slot's locking direction), in the CAD
frame and units. At each one the scan's surface is the plane through its 20 nearest scan points
(those within ``radius``, at least 5); the rigid motion that puts every such local surface through its reference point
along
its direction is solved by least squares. The points must fix all six degrees of freedom (the
classic 3-2-1: three along a plane's normal, two along a second direction, one along a third),
else the alignment is refused with how many they fix.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import Outcome, ParameterError
from scanqc.registration.fit.lsq import fit_plane
from scanqc.registration.transforms import make_transform


def rps_point(spec: str) -> tuple[NDArray, NDArray | None]:
    try:
        v = [float(x) for x in str(spec).split(",")]
    except ValueError:
        v = []
    if (
        len(v) not in (3, 6)
        or not np.all(np.isfinite(v))
        or np.max(np.abs(v[:3])) > 1e12
        or (len(v) == 6 and np.linalg.norm(v[3:]) < 1e-12)
    ):
        raise ParameterError(f"RPS point {spec!r}: give x,y,z or x,y,z,dx,dy,dz (CAD frame)")
    d = np.asarray(v[3:]) / np.linalg.norm(v[3:]) if len(v) == 6 else None
    return np.asarray(v[:3]), d


def _rotvec(w: NDArray) -> NDArray:
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def rps_transform(X: NDArray, surface, specs, *, radius: float) -> Outcome[NDArray]:
    """4 x 4 moving the scan ``X`` (CAD frame) onto its reference points, or why it cannot be done."""
    from scipy.spatial import cKDTree

    tree = cKDTree(X)
    P, D, M = [], [], []
    for spec in specs:
        p, d = rps_point(spec)
        if d is None:
            c = surface.closest(p[None])
            d = surface.face_normals[c["face"][0]] * surface._flip
        dist, near = tree.query(p, k=min(20, len(X)))
        if len(X) < 5 or dist[min(4, len(dist) - 1)] > radius:
            return Outcome.refused(
                "rps_unavailable",
                f"RPS point {spec}: fewer than 5 scan points within {radius:.4g} of it (is it on the scanned surface?)",
                point=spec,
            )
        near = near[dist <= radius]
        f = fit_plane(X[near], normal_hint=d)
        P.append(p)
        D.append(d)
        c, n = f.params["point"], f.params["normal"]
        M.append(p - ((p - c) @ n) * n)  # the scan's local surface where it passes the reference point
    P, D, M = np.array(P), np.array(D), np.array(M)
    J = np.column_stack([np.cross(M, D), D])  # d/d(w, t) of ((R m + t) - p) . d at the identity
    rank = int(np.linalg.matrix_rank(J, tol=1e-9 * max(1.0, float(np.abs(J).max()))))
    if rank < 6:
        return Outcome.refused(
            "rps_unavailable",
            f"the {len(P)} RPS points fix {rank} of the 6 degrees of freedom (3-2-1: three along one direction, "
            "two along a second, one along a third)",
            rank=rank,
        )
    x = np.zeros(6)
    for _ in range(10):
        R = _rotvec(x[:3])
        r = np.einsum("ij,ij->i", M @ R.T + x[3:] - P, D)
        Jk = np.column_stack([np.cross(M @ R.T, D), D])
        step = np.linalg.lstsq(Jk, -r, rcond=None)[0]
        x = x + step
        if np.linalg.norm(step) < 1e-14:
            break
    return Outcome.of(make_transform(_rotvec(x[:3]), x[3:]))
