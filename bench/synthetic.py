"""Synthetic scans of real CAD parts with known deviations (tests and benchmarks).

A scan is ray-cast from several viewpoints (parallel rays, as a structured-light head sees a
part), gets smooth bumps and dents (raised-cosine profiles along the outward normal) and
Gaussian noise. The truth is the exact signed distance of the final points to the CAD in the
CAD's own frame.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.geometry import Mesh
from scanqc.registration.kernels.o3d import o3d


def raycast_scan(mesh: Mesh, *, directions, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points where parallel rays along each direction hit the mesh, with the hit faces' normals."""
    m = o3d()
    scene = m.t.geometry.RaycastingScene()
    scene.add_triangles(m.core.Tensor(mesh.vertices.astype(np.float32)), m.core.Tensor(mesh.faces.astype(np.uint32)))
    c = (mesh.vertices.min(0) + mesh.vertices.max(0)) / 2
    R = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) / 2 * 1.05
    fn = np.cross(*(mesh.vertices[mesh.faces[:, k]] - mesh.vertices[mesh.faces[:, 0]] for k in (1, 2)))
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)  # degenerate triangles (CTC-02) stay zero
    pts, nrm = [], []
    for d in directions:
        d = np.asarray(d, float) / np.linalg.norm(d)
        a = np.cross(d, [0, 0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(d, a)
        g = np.arange(-R, R, spacing)
        u, v = np.meshgrid(g, g)
        origins = c - 2 * R * d + u.reshape(-1, 1) * a + v.reshape(-1, 1) * b
        rays = np.hstack([origins, np.tile(d, (len(origins), 1))]).astype(np.float32)
        hit = scene.cast_rays(m.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t)
        pts.append(origins[ok] + t[ok, None] * d)
        nrm.append(fn[hit["primitive_ids"].numpy()[ok].astype(np.int64)])
    return np.vstack(pts), np.vstack(nrm)


def add_defects(points, normals, defects):
    """defects: [(centre, radius, height)]; height > 0 = bump (excess), < 0 = dent (missing)."""
    P = points.copy()
    for c, r, h in defects:
        dist = np.linalg.norm(points - np.asarray(c), axis=1)
        prof = np.where(dist < r, 0.5 * (1 + np.cos(np.pi * dist / r)), 0.0)
        P += (h * prof)[:, None] * normals
    return P


def part_scan(mesh: Mesh, rng, *, spacing: float, noise: float, defects=()):
    dirs = [(-1, -0.6, -1.2), (1, -0.3, -1.0), (0.2, 1.0, -1.1), (-0.4, 0.2, -1.0)]
    P, N = raycast_scan(mesh, directions=dirs, spacing=spacing)
    P = add_defects(P, N, defects)
    return P + rng.normal(scale=noise, size=P.shape), N
