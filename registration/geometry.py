"""The two geometry containers the library passes around: frozen, validated, numpy inside."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError


def _check_points(a, name: str, what: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{what} must have shape (N, 3), got {arr.shape}", path=name or None)
    return np.ascontiguousarray(arr)


@dataclass(frozen=True, eq=False)
class PointCloud:
    """points : (N, 3) float64 in file units; colors : (N, 3) float64 in [0, 1] or None;
    normals : (N, 3) float64 unit vectors or None; name : where it came from (file path or label)."""

    points: NDArray[np.float64]
    colors: NDArray[np.float64] | None = None
    normals: NDArray[np.float64] | None = None
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = _check_points(self.points, self.name, "points")
        object.__setattr__(self, "points", pts)
        for attr in ("colors", "normals"):
            v = getattr(self, attr)
            if v is not None:
                v = _check_points(v, self.name, attr)
                if len(v) != len(pts):
                    raise InputError(f"{attr} has {len(v)} rows for {len(pts)} points", path=self.name or None)
                object.__setattr__(self, attr, v)

    def __len__(self) -> int:
        return len(self.points)

    def select(self, mask_or_index) -> PointCloud:
        """A new cloud with the rows picked by a boolean mask or index array."""
        pick = lambda a: None if a is None else a[mask_or_index]  # noqa: E731
        return PointCloud(self.points[mask_or_index], pick(self.colors), pick(self.normals), self.name, dict(self.meta))

    def transformed(self, T) -> PointCloud:
        from scanqc.registration.transforms import apply, rotate

        n = None if self.normals is None else rotate(T, self.normals)
        return PointCloud(apply(T, self.points), self.colors, n, self.name, dict(self.meta))


@dataclass(frozen=True, eq=False)
class Mesh:
    """vertices : (V, 3) float64; faces : (F, 3) int64 vertex indices; name : source label;
    units : the length unit when the file declares one (STEP), else None."""

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    name: str = ""
    vertex_colors: NDArray[np.float64] | None = None
    units: str | None = None  # known only when the file declares it (STEP)
    brep: object | None = None  # scanqc.registration.cad.brep.BRep for a STEP part: faces per triangle, PMI

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _check_points(self.vertices, self.name, "vertices"))
        f = np.asarray(self.faces)
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and not np.issubdtype(f.dtype, np.integer)):
            raise InputError(f"faces must be (F, 3) integers, got {f.shape}", path=self.name or None)
        f = f.astype(np.int64)
        if f.size and (f.min() < 0 or f.max() >= len(self.vertices)):
            raise InputError("faces index vertices that do not exist", path=self.name or None)
        object.__setattr__(self, "faces", f)

    @property
    def area(self) -> float:
        return float(self.triangle_areas().sum())

    def triangle_areas(self) -> NDArray[np.float64]:
        v = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def sample_points(self, spacing: float, *, seed: int = 0, max_points: int = 2_000_000) -> PointCloud:
        """Area-uniform random points on the surface, about one per ``spacing**2`` of area,
        with the face normals (as wound) as normals."""
        if not spacing > 0:
            raise InputError("sampling spacing must be > 0", path=self.name or None)
        areas = self.triangle_areas()
        total = float(areas.sum())
        if total <= 0:
            raise InputError("mesh has zero surface area", path=self.name or None)
        n = int(np.clip(total / spacing**2, 1000, max_points))
        rng = np.random.default_rng(seed)
        tri = rng.choice(len(areas), size=n, p=areas / total)
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        a, b, c = (self.vertices[self.faces[tri, k]] for k in range(3))
        pts = a + u[:, None] * (b - a) + v[:, None] * (c - a)
        fn = np.cross(b - a, c - a)
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
        return PointCloud(pts, None, fn, self.name, {"sampled_from_mesh": True})


def pick_point(points: NDArray, ray_origin, ray_direction, *, radius: float) -> int | None:
    """Index of the point a click ray hits: among points within ``radius`` of the ray and in front
    of its origin, the nearest to the origin (None when the ray passes no point)."""
    P = np.asarray(points, dtype=np.float64)
    o = np.asarray(ray_origin, dtype=np.float64).reshape(3)
    d = np.asarray(ray_direction, dtype=np.float64).reshape(3)
    n = np.linalg.norm(d)
    if not n > 0 or len(P) == 0:
        return None
    d = d / n
    V = P - o
    along = V @ d
    perp2 = np.einsum("ij,ij->i", V, V) - along * along
    ok = (along > 0) & (perp2 <= radius * radius)
    if not ok.any():
        return None
    idx = np.flatnonzero(ok)
    # the front-most surface: nearest along the ray, within a band of the radius
    front = along[idx].min()
    near = idx[along[idx] <= front + 2 * radius]
    return int(near[np.argmin(perp2[near])])
