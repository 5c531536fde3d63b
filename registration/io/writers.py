"""Writers: points (PLY binary, PCD, XYZ/CSV text) and meshes (PLY, STL, OBJ, OFF, GLB). Each writes
a temporary sibling first and renames it into place, so a failure never leaves a half-written file."""

from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh, PointCloud


@contextlib.contextmanager
def atomic(path: str | os.PathLike):
    """Yield a temporary path beside ``path`` (same extension); on success it replaces ``path``."""
    p = Path(path)
    tmp = p.with_name(f".{p.stem}.{uuid.uuid4().hex[:8]}.partial{p.suffix}")
    try:
        yield tmp
        os.replace(tmp, p)
    except OSError as exc:
        raise InputError(f"could not write file ({exc.strerror or type(exc).__name__})", path=str(p)) from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def save_points(path: str | os.PathLike, cloud: PointCloud) -> None:
    """Write a cloud as PLY (binary, float64), PCD, LAS/LAZ (the cloud's own scale and offset when
    it was read from one) or XYZ/CSV text, keeping colours and normals where the format can."""
    from scanqc.registration.kernels.o3d import cloud as to_o3d
    from scanqc.registration.kernels.o3d import o3d

    p = Path(path)
    ext = p.suffix.lower()
    if ext in (".xyz", ".txt", ".csv", ".asc"):
        sep = "," if ext == ".csv" else " "
        cols = [cloud.points] + ([cloud.normals] if cloud.normals is not None else [])
        with atomic(p) as tmp:
            np.savetxt(tmp, np.hstack(cols), fmt="%.9g", delimiter=sep)
        return
    if ext in (".las", ".laz"):
        from scanqc.registration.io.las import write_las

        with atomic(p) as tmp:
            write_las(tmp, cloud)
        return
    if ext not in (".ply", ".pcd"):
        raise InputError(f"cannot write format '{ext}'; use .ply, .pcd, .las, .laz or .xyz", path=str(p))
    pc = to_o3d(cloud.points, cloud.normals)
    if cloud.colors is not None:
        pc.colors = o3d().utility.Vector3dVector(cloud.colors)
    with atomic(p) as tmp:
        if not o3d().io.write_point_cloud(str(tmp), pc, write_ascii=False):
            raise OSError(0, "Open3D could not write it")


def save_mesh(path: str | os.PathLike, mesh: Mesh) -> None:
    """Write a triangle mesh (PLY binary, STL, OBJ, OFF, GLB; by extension) through trimesh."""
    import trimesh

    p = Path(path)
    ext = p.suffix.lower()
    if ext not in (".ply", ".stl", ".obj", ".off", ".glb"):
        raise InputError(f"cannot write a mesh as '{ext}'; use .ply, .stl, .obj, .off or .glb", path=str(p))
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    if mesh.vertex_colors is not None:
        tm.visual.vertex_colors = (np.clip(mesh.vertex_colors, 0, 1) * 255).astype(np.uint8)
    with atomic(p) as tmp:
        tm.export(str(tmp))
