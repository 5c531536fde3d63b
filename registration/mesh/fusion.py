"""Fusing posed scans into one surface: TSDF integration of per-scan depth images (Open3D's scalable
TSDF volume), screened Poisson (Open3D) as the alternative, and a voxel-deduplicated merged cloud.

A TSDF volume integrates depth images seen from the sensor, so each scan is projected to a
depth image from its viewpoint. When a scan does not carry its sensor origin, the viewpoint is
estimated from its oriented normals (the scanner looked against the mean surface normal) and the
result says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.preprocess import voxel_downsample
from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh
from scanqc.registration.kernels.o3d import cloud as _pc
from scanqc.registration.kernels.o3d import o3d


@dataclass(frozen=True)
class Viewpoint:
    """Where a scan was seen from (world frame): sensor position and the viewing direction."""

    origin: NDArray[np.float64]
    direction: NDArray[np.float64]  # unit, from the sensor towards the scan
    estimated: bool  # True: from the normals, not from the file
    agreement: float  # share of normals that face the sensor (1 = all)


def estimate_viewpoint(points: NDArray, normals: NDArray) -> Viewpoint:
    """A sensor position in front of the scan, against its mean (outward) normal, at 1.5 scan
    diameters from the centroid so the perspective is mild."""
    P = np.asarray(points, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    m = N.mean(axis=0)
    if not np.linalg.norm(m) > 1e-6:
        raise InputError("normals point every way: no viewpoint can be estimated for TSDF fusion")
    d = m / np.linalg.norm(m)
    c = P.mean(axis=0)
    diameter = float(np.linalg.norm(np.ptp(P, axis=0)))
    origin = c + d * 1.5 * max(diameter, 1e-12)
    agreement = float(np.mean(N @ d > 0))
    return Viewpoint(origin, -d, True, agreement)


def known_viewpoint(points: NDArray, origin: NDArray) -> Viewpoint:
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    v = np.asarray(points).mean(axis=0) - o
    n = float(np.linalg.norm(v))
    # a sensor amid its points (LiDAR) has no single direction: tsdf_fuse then uses six cube faces
    return Viewpoint(o, v / n if n > 1e-12 else np.array([0.0, 0.0, 1.0]), False, 1.0)


def _camera(view: Viewpoint) -> NDArray[np.float64]:
    """World -> camera (z along the viewing direction, Open3D's extrinsic)."""
    z = view.direction
    a = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world
    E = np.eye(4)
    E[:3, :3] = R
    E[:3, 3] = -R @ view.origin
    return E


@dataclass(frozen=True, eq=False)
class DepthImage:
    depth: NDArray[np.float32]  # (H, W), 0 = no data
    fx: float
    cx: float
    cy: float
    extrinsic: NDArray[np.float64]

    @property
    def valid(self) -> float:
        return float(np.mean(self.depth > 0))


def depth_image(points_world: NDArray, view: Viewpoint, pixel: float, *, max_side: int = 3000) -> DepthImage:
    """Project a scan to a depth image from ``view``: one pixel covers about ``pixel`` at the scan,
    nearest point per pixel, single-pixel gaps filled from at least five neighbours that agree."""
    from scipy import ndimage

    E = _camera(view)
    C = points_world @ E[:3, :3].T + E[:3, 3]
    front = C[:, 2] > 1e-9
    if front.mean() < 0.99:
        raise InputError("scan points lie behind the estimated sensor: cannot project it to a depth image")
    C = C[front]
    zc = float(np.median(C[:, 2]))
    f = zc / pixel
    u, v = f * C[:, 0] / C[:, 2], f * C[:, 1] / C[:, 2]
    side = max(np.ptp(u), np.ptp(v))
    if side > max_side - 4:  # keep the image bounded: coarser pixels
        f *= (max_side - 4) / side
        u, v = f * C[:, 0] / C[:, 2], f * C[:, 1] / C[:, 2]
    cx, cy = 2.0 - u.min(), 2.0 - v.min()
    W, H = int(np.ceil(u.max() + cx)) + 3, int(np.ceil(v.max() + cy)) + 3
    iu, iv = np.floor(u + cx + 0.5).astype(np.int64), np.floor(v + cy + 0.5).astype(np.int64)
    flat = np.full(H * W, np.inf)
    np.minimum.at(flat, iv * W + iu, C[:, 2])
    depth = flat.reshape(H, W)
    valid = np.isfinite(depth)
    # fill one-pixel holes inside the scanned area (the projection of a regular scan leaves some)
    dz = np.where(valid, depth, 0.0)
    cnt = ndimage.convolve(valid.astype(np.float64), np.ones((3, 3)), mode="constant")
    tot = ndimage.convolve(dz, np.ones((3, 3)), mode="constant")
    hi = ndimage.maximum_filter(np.where(valid, depth, -np.inf), size=3)
    lo = ndimage.minimum_filter(np.where(valid, depth, np.inf), size=3)
    fill = ~valid & (cnt >= 5) & (hi - lo < 4 * pixel)
    depth[fill] = tot[fill] / cnt[fill]
    depth[~np.isfinite(depth)] = 0.0
    return DepthImage(depth.astype(np.float32), float(f), float(cx), float(cy), E)


def _cube_images(points: NDArray, view: Viewpoint, pixel: float) -> list[DepthImage]:
    """Depth images on the six faces of a cube around a sensor that sits among its points."""
    out = []
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        face = Viewpoint(view.origin, axis, False, 1.0)
        E = _camera(face)
        C = points @ E[:3, :3].T + E[:3, 3]
        m = (C[:, 2] > 1e-9) & (np.abs(C[:, 0]) <= C[:, 2]) & (np.abs(C[:, 1]) <= C[:, 2])
        if m.sum() >= 10:
            out.append(depth_image(points[m], face, pixel))
    if not out:
        raise InputError("no scan points around the sensor origin: cannot build depth images")
    return out


def _o3d_mesh_to_mesh(m, name: str, shift: NDArray) -> Mesh:
    V = np.asarray(m.vertices, dtype=np.float64) + shift
    F = np.asarray(m.triangles, dtype=np.int64)
    return Mesh(V, F, name)


def _clean(m, *, min_component_share: float = 0.01):
    """Drop degenerate triangles and small disconnected fragments (under ``min_component_share``
    of the surface area)."""
    m.remove_degenerate_triangles()
    m.remove_duplicated_triangles()
    m.remove_duplicated_vertices()
    m.remove_non_manifold_edges()
    if len(m.triangles) == 0:
        return m
    labels, counts, areas = m.cluster_connected_triangles()
    labels, areas = np.asarray(labels), np.asarray(areas)
    small = areas < min_component_share * areas.sum()
    m.remove_triangles_by_mask(small[labels])
    m.remove_unreferenced_vertices()
    m.compute_vertex_normals()
    return m


def tsdf_fuse(
    scans: list[NDArray],
    views: list[Viewpoint],
    *,
    voxel: float,
    pixel: float,
    truncation: float | None = None,
    max_resolution: int = 256,
    on_scan=None,
) -> tuple[Mesh, list[DepthImage], float]:
    """Integrate posed scans (world frame) into a scalable TSDF volume and extract its surface.

    ``voxel``: TSDF voxel; ``pixel``: depth-image pixel footprint at the scan (about the spacing);
    ``truncation``: signed-distance band (default 4 voxels). Returns the mesh, the depth images and
    the voxel really used (coarser than asked when the scene needs more than ``max_resolution``
    voxels a side)."""
    if not scans:
        raise InputError("no scans to fuse")
    m3 = o3d()
    allp = np.vstack([s[:: max(1, len(s) // 20000)] for s in scans])
    shift = np.median(allp, axis=0)
    trunc = truncation or 4.0 * voxel
    lo, hi = np.min(np.vstack([s.min(0) for s in scans]), axis=0), np.max(np.vstack([s.max(0) for s in scans]), axis=0)
    length = float(np.max(hi - lo)) + 4.0 * trunc
    # Open3D's dense volume (its hashed volumes integrate nothing in the 0.20 CPU build, measured):
    # the resolution is capped, so a large scene gets coarser voxels (reported by the caller)
    res = int(min(max_resolution, np.ceil(length / voxel)))
    voxel_used = length / res
    corner = lo - 2.0 * trunc - shift
    vol = m3.pipelines.integration.UniformTSDFVolume(
        length=length,
        resolution=res,
        sdf_trunc=float(max(trunc, 2.0 * voxel_used)),
        color_type=m3.pipelines.integration.TSDFVolumeColorType.NoColor,
        origin=corner,
    )
    images = []
    for k, (P, view) in enumerate(zip(scans, views)):
        local_view = Viewpoint(view.origin - shift, view.direction, view.estimated, view.agreement)
        Pl = P - shift
        try:
            parts = [depth_image(Pl, local_view, pixel)]
        except InputError:
            if view.estimated:
                raise
            parts = _cube_images(Pl, local_view, pixel)  # a sensor inside the scene (LiDAR): six faces
        for img in parts:
            H, W = img.depth.shape
            intr = m3.camera.PinholeCameraIntrinsic(W, H, img.fx, img.fx, img.cx, img.cy)
            color = m3.geometry.Image(np.zeros((H, W, 3), dtype=np.uint8))
            rgbd = m3.geometry.RGBDImage.create_from_color_and_depth(
                color,
                m3.geometry.Image(img.depth),
                depth_scale=1.0,
                depth_trunc=float(img.depth.max() * 2 + 1),
                convert_rgb_to_intensity=False,
            )
            vol.integrate(rgbd, intr, img.extrinsic)
            images.append(img)
        if on_scan is not None:
            on_scan(k)
    mesh = _clean(vol.extract_triangle_mesh())
    if len(mesh.triangles) == 0:
        raise InputError("TSDF fusion produced an empty surface")
    return _o3d_mesh_to_mesh(mesh, "tsdf", shift), images, voxel_used


def poisson_fuse(points: NDArray, normals: NDArray, *, voxel: float, density_quantile: float = 0.0) -> Mesh:
    """Screened Poisson reconstruction (Open3D / Kazhdan) of oriented points; the octree depth
    follows ``voxel``. Watertight unless ``density_quantile`` > 0 trims the least supported vertices."""
    m3 = o3d()
    shift = np.median(points[:: max(1, len(points) // 5000)], axis=0)
    pc = _pc(points - shift, normals)
    extent = float(np.max(np.ptp(points, axis=0)))
    depth = int(np.clip(np.ceil(np.log2(1.1 * extent / voxel)), 5, 11))
    mesh, dens = m3.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=depth, scale=1.1, linear_fit=False)
    if density_quantile > 0:
        dens = np.asarray(dens)
        mesh.remove_vertices_by_mask(dens < np.quantile(dens, density_quantile))
    mesh = _clean(mesh)
    if len(mesh.triangles) == 0:
        raise InputError("Poisson reconstruction produced an empty surface")
    return _o3d_mesh_to_mesh(mesh, "poisson", shift)


def merge(points: list[NDArray], normals: list[NDArray], voxel: float) -> tuple[NDArray, NDArray]:
    """All posed points on one voxel grid: one averaged point (and normal) per occupied voxel."""
    P = np.vstack(points)
    N = np.vstack(normals)
    shift = np.median(P[:: max(1, len(P) // 5000)], axis=0)
    Q, M = voxel_downsample(P - shift, voxel, N)
    return Q + shift, M
