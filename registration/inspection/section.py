"""Sections: a plane's cut through the inspected scan and through the nominal, in 2-D.

A section is given as ``"z=12.5"`` (a plane normal to an axis, at that coordinate) or as
``"px,py,pz,nx,ny,nz"`` (a point and a normal), in the CAD's frame and units. The cut keeps the scan
points within half a thickness of the plane (by default one point spacing) with their signed
deviations and closest CAD points, and the nominal's outline (the CAD triangles crossing the
plane, as segments), all in the plane's own 2-D coordinates (u, v).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError

_AXIS = re.compile(r"^\s*([xyzXYZ])\s*=\s*([-+0-9.eE]+)\s*$")


@dataclass(frozen=True, eq=False)
class SectionPlane:
    name: str
    point: NDArray[np.float64]
    normal: NDArray[np.float64]


def section_plane(spec: str) -> SectionPlane:
    """Parse ``"z=12.5"`` or ``"px,py,pz,nx,ny,nz"``; a clear error for anything else."""
    text = str(spec).strip()
    m = _AXIS.match(text)
    try:
        if m:
            axis = "xyz".index(m.group(1).lower())
            n = np.eye(3)[axis]
            return SectionPlane(f"{m.group(1).lower()}={float(m.group(2)):g}", n * float(m.group(2)), n)
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6 or not np.all(np.isfinite(v)) or np.linalg.norm(v[3:]) < 1e-12 or np.max(np.abs(v[:3])) > 1e12:
        raise ParameterError(
            f"section {spec!r}: give an axis value like z=12.5 or a point and a normal px,py,pz,nx,ny,nz"
        )
    n = np.asarray(v[3:]) / np.linalg.norm(v[3:])
    return SectionPlane(text.replace(" ", ""), np.asarray(v[:3]), n)


@dataclass(frozen=True, eq=False)
class SectionCut:
    plane: SectionPlane
    u_axis: NDArray[np.float64]
    v_axis: NDArray[np.float64]
    thickness: float
    index: NDArray[np.int64]  # scan points in the cut
    points_uv: NDArray[np.float64]
    closest_uv: NDArray[np.float64]
    deviations: NDArray[np.float64]
    nominal_uv: NDArray[np.float64]  # (M, 2, 2) segments of the CAD's outline

    def to_dict(self) -> dict:
        d = self.deviations
        stats = (
            {
                "min": float(d.min()),
                "max": float(d.max()),
                "mean": float(d.mean()),
                "rms": float(np.sqrt(np.mean(d**2))),
            }
            if len(d)
            else {}
        )
        return {
            "name": self.plane.name,
            "point": self.plane.point.tolist(),
            "normal": self.plane.normal.tolist(),
            "u_axis": self.u_axis.tolist(),
            "v_axis": self.v_axis.tolist(),
            "thickness": self.thickness,
            "n_points": int(len(d)),
            "n_nominal_segments": int(len(self.nominal_uv)),
            **stats,
            "note": ""
            if len(d)
            else ("the plane misses the part" if not len(self.nominal_uv) else "no scan points in the cut"),
        }


def _axes(n: NDArray) -> tuple[NDArray, NDArray]:
    a = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = a - (a @ n) * n
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def outline(vertices: NDArray, faces: NDArray, point: NDArray, normal: NDArray) -> NDArray:
    """(M, 2, 3) segments where the triangles cross the plane."""
    s = (vertices - point) @ normal
    S = s[faces]
    cross = (S.min(1) < 0) & (S.max(1) > 0)
    F, S = faces[cross], S[cross]
    pts = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        sa, sb = S[:, a], S[:, b]
        t = np.where((sa * sb) < 0, sa / np.where(sa != sb, sa - sb, 1.0), np.nan)
        pts.append(vertices[F[:, a]] + t[:, None] * (vertices[F[:, b]] - vertices[F[:, a]]))
    P = np.stack(pts, axis=1)  # (M, 3 edges, 3); one edge is nan (or a vertex on the plane)
    ok = ~np.isnan(P[:, :, 0])
    keep = ok.sum(1) >= 2
    P, ok = P[keep], ok[keep]
    first = np.argmax(ok, axis=1)
    last = 2 - np.argmax(ok[:, ::-1], axis=1)
    rows = np.arange(len(P))
    return np.stack([P[rows, first], P[rows, last]], axis=1)


def cut(plane: SectionPlane, X: NDArray, dev: NDArray, closest: NDArray, mesh, *, thickness: float) -> SectionCut:
    """The section of the inspected scan ``X`` (CAD frame) with its deviations and closest points."""
    u, v = _axes(plane.normal)
    d = (X - plane.point) @ plane.normal
    idx = np.flatnonzero(np.abs(d) <= thickness / 2)
    to_uv = lambda P: np.column_stack([(P - plane.point) @ u, (P - plane.point) @ v])  # noqa: E731
    seg = outline(mesh.vertices, mesh.faces, plane.point, plane.normal)
    nominal = np.stack([to_uv(seg[:, 0]), to_uv(seg[:, 1])], axis=1) if len(seg) else np.zeros((0, 2, 2))
    return SectionCut(
        plane=plane,
        u_axis=u,
        v_axis=v,
        thickness=float(thickness),
        index=idx,
        points_uv=to_uv(X[idx]),
        closest_uv=to_uv(closest[idx]),
        deviations=np.asarray(dev)[idx],
        nominal_uv=nominal,
    )
