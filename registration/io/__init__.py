"""Readers and writers, dispatched through one table per direction: :mod:`.ply`, :mod:`.pcd`,
:mod:`.text` (XYZ / PTS / CSV, NPY), :mod:`.las` (LAS / LAZ), :mod:`.e57`, :mod:`.ptx`, :mod:`.mesh`
(trimesh, STEP), :mod:`.writers`. E57 and PTX files may hold several scans, each with a stored pose:
:func:`load_scans` gives them one by one, :func:`load` as one cloud in the file's frame.

Every reader either returns a non-empty, finite, plausible geometry or raises :class:`InputError`
naming the file and the kind of problem (never quoting its content). Non-finite rows (a scanner's
missing returns) are dropped and counted in ``meta["dropped_nonfinite"]``; a file with no finite
point at all is an error.

May import: cad/ (STEP through OpenCascade), kernels/ and the library's root modules.
"""

from __future__ import annotations

import os

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh, PointCloud
from scanqc.registration.io.common import check_file
from scanqc.registration.io.e57 import StoredScan, read_e57, read_e57_scans
from scanqc.registration.io.las import read_las
from scanqc.registration.io.mesh import read_mesh
from scanqc.registration.io.pcd import read_pcd
from scanqc.registration.io.ply import ply_has_faces, read_ply_points
from scanqc.registration.io.ptx import read_ptx, read_ptx_scans
from scanqc.registration.io.text import read_ascii, read_npy
from scanqc.registration.io.writers import atomic, save_mesh, save_points

POINT_FORMATS = (
    ".ply",
    ".pcd",
    ".xyz",
    ".xyzn",
    ".xyzrgb",
    ".pts",
    ".csv",
    ".txt",
    ".asc",
    ".ds",
    ".npy",
    ".las",
    ".laz",
    ".e57",
    ".ptx",
)
MULTI_SCAN_FORMATS = (".e57", ".ptx")  # one file may hold several scans, each with its stored pose
MESH_FORMATS = (".stl", ".obj", ".off", ".ply", ".glb", ".gltf", ".step", ".stp")


def available_formats() -> dict[str, tuple[str, ...]]:
    return {"points": POINT_FORMATS, "mesh": MESH_FORMATS}


_POINT_READERS = {
    ".ply": read_ply_points,
    ".pcd": read_pcd,
    ".npy": read_npy,
    ".las": read_las,
    ".laz": read_las,
    ".e57": read_e57,
    ".ptx": read_ptx,
    **{ext: read_ascii for ext in (".xyz", ".xyzn", ".xyzrgb", ".pts", ".csv", ".txt", ".asc", ".ds")},
}
_MESH_READERS = {ext: read_mesh for ext in MESH_FORMATS}


def load(path: str | os.PathLike) -> PointCloud | Mesh:
    """Read a file as what it holds: a :class:`Mesh` when it has triangles, else a :class:`PointCloud`."""
    p = check_file(path)
    ext = p.suffix.lower()
    if ext == ".ply":
        return read_mesh(p) if ply_has_faces(p) else read_ply_points(p)
    if ext in _MESH_READERS:
        return _MESH_READERS[ext](p)
    if ext in _POINT_READERS:
        try:
            return _POINT_READERS[ext](p)
        except MemoryError:
            raise InputError("too large to read in the memory available", path=str(p)) from None
        except OSError as exc:
            raise InputError(f"cannot be read ({exc.strerror or type(exc).__name__})", path=str(p)) from None
    supported = sorted(set(POINT_FORMATS) | set(MESH_FORMATS))
    raise InputError(f"unknown format '{ext or '(no extension)'}'; supported: {', '.join(supported)}", path=str(p))


def load_points(path: str | os.PathLike) -> PointCloud:
    """Read a file as points. A mesh gives its vertices (use :func:`load` and
    :meth:`Mesh.sample_points` for an area-uniform sampling)."""
    g = load(path)
    if isinstance(g, Mesh):
        from scanqc.registration.cloud.preprocess import sorted_unique

        used = sorted_unique(g.faces)
        return PointCloud(g.vertices[used], None if g.vertex_colors is None else g.vertex_colors[used], None, g.name)
    return g


def load_scans(path: str | os.PathLike) -> list[StoredScan]:
    """The scans of a file one by one, each in its own frame with its stored pose to the file's
    frame (None where none is stored): several for a multi-scan E57 or PTX, else the one cloud."""
    p = check_file(path)
    ext = p.suffix.lower()
    if ext in MULTI_SCAN_FORMATS:
        try:
            return (read_e57_scans if ext == ".e57" else read_ptx_scans)(p)
        except MemoryError:
            raise InputError("too large to read in the memory available", path=str(p)) from None
    return [StoredScan(load_points(p), None)]


def load_mesh(path: str | os.PathLike) -> Mesh:
    g = load(path)
    if not isinstance(g, Mesh):
        raise InputError("file holds points, not a triangle mesh", path=str(path))
    return g


__all__ = [
    "POINT_FORMATS",
    "MESH_FORMATS",
    "MULTI_SCAN_FORMATS",
    "StoredScan",
    "available_formats",
    "atomic",
    "load",
    "load_mesh",
    "load_points",
    "load_scans",
    "save_mesh",
    "save_points",
    "ply_has_faces",
]
