"""Readers and writers, dispatched through one table per direction.

Every reader either returns a non-empty, finite geometry or raises :class:`InputError` naming the
file and the reason. Non-finite rows (a scanner's missing returns) are dropped and counted in
``meta["dropped_nonfinite"]``; a file with no finite point at all is an error.
"""

from __future__ import annotations

import logging
import os
import re
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .geometry import Mesh, PointCloud

log = logging.getLogger(__name__)

POINT_FORMATS = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts", ".csv", ".txt", ".asc", ".npy")
MESH_FORMATS = (".stl", ".obj", ".off", ".ply", ".glb", ".gltf", ".step", ".stp")


def available_formats() -> dict[str, tuple[str, ...]]:
    return {"points": POINT_FORMATS, "mesh": MESH_FORMATS}


def _check_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputError("file does not exist", path=str(p))
    if not p.is_file():
        raise InputError("not a regular file", path=str(p))
    if p.stat().st_size == 0:
        raise InputError("file is empty (0 bytes)", path=str(p))
    return p


def _finite(cloud_pts, colors, normals, path: str) -> PointCloud:
    pts = np.asarray(cloud_pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError("no points could be read", path=path)
    ok = np.all(np.isfinite(pts), axis=1)
    dropped = int((~ok).sum())
    if not ok.any():
        raise InputError(f"all {len(pts)} points are NaN or infinite", path=path)
    if dropped:
        log.warning("%s: dropped %d non-finite points of %d", path, dropped, len(pts))
    pick = lambda a: None if a is None or len(a) != len(pts) else np.asarray(a, np.float64)[ok]  # noqa: E731
    normals = pick(normals)
    if normals is not None and not np.all(np.isfinite(normals)):
        normals = None
    return PointCloud(pts[ok], pick(colors), normals, path, {"dropped_nonfinite": dropped, "n_read": len(pts)})


# ----------------------------------------------------------------------------- PLY
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _ply_header(p: Path) -> dict:
    """Parsed PLY header: format, header byte length, and elements [(name, count, [(prop, type | None)])]
    (type None marks a list property). Raises on a file that is not PLY."""
    with open(p, "rb") as fh:
        if fh.readline().strip() != b"ply":
            raise InputError("not a PLY file (missing 'ply' magic line)", path=str(p))
        fmt, elements = None, []
        for _ in range(100000):
            line = fh.readline()
            if not line:
                raise InputError("PLY header has no 'end_header'", path=str(p))
            words = line.decode("ascii", "replace").split()
            if not words:
                continue
            if words[0] == "format" and len(words) >= 2:
                fmt = words[1]
            elif words[0] == "element" and len(words) >= 3:
                try:
                    elements.append((words[1], int(words[2]), []))
                except ValueError:
                    raise InputError(f"bad PLY element line: {line.strip()!r}", path=str(p)) from None
            elif words[0] == "property" and elements:
                if words[1] == "list":
                    elements[-1][2].append((words[-1], None))
                elif len(words) >= 3 and words[1] in _PLY_TYPES:
                    elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
                else:
                    raise InputError(f"unknown PLY property type: {line.strip()!r}", path=str(p))
            elif words[0] == "end_header":
                if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
                    raise InputError(f"unknown PLY format {fmt!r}", path=str(p))
                return {"format": fmt, "header_bytes": fh.tell(), "elements": elements}
    raise InputError("PLY header too long", path=str(p))


def ply_has_faces(path: str | os.PathLike) -> bool:
    h = _ply_header(_check_file(path))
    return any(name == "face" and n > 0 for name, n, _ in h["elements"])


def _ply_columns(names: list[str], data: dict) -> tuple:
    def pick(*cands):
        for group in cands:
            if all(c in data for c in group):
                return np.column_stack([np.asarray(data[c], dtype=np.float64) for c in group])
        return None

    xyz = pick(("x", "y", "z"))
    normals = pick(("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
    colors = pick(("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
    if colors is not None:
        colors = colors / 255.0 if np.nanmax(colors) > 1.0 else colors
    return xyz, normals, colors


def _read_o3d_cloud(p: Path) -> PointCloud:
    from ._o3d import o3d

    pc = o3d().io.read_point_cloud(str(p), remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pc.points)
    if len(pts) == 0:
        raise InputError("no points could be read (corrupt or truncated file?)", path=str(p))
    colors = np.asarray(pc.colors) if pc.has_colors() else None
    normals = np.asarray(pc.normals) if pc.has_normals() else None
    return _finite(pts, colors, normals, str(p))


def _read_pcd(p: Path) -> PointCloud:
    """PCD (ascii, binary, binary_compressed) through Open3D, after checking that the data the
    header declares is really there (Open3D pads a short file with zeros)."""
    fields: dict[str, list[str]] = {}
    with open(p, "rb") as fh:
        for _ in range(64):
            line = fh.readline()
            if not line:
                break
            words = line.decode("ascii", "replace").split()
            if words and not words[0].startswith("#"):
                fields[words[0].upper()] = words[1:]
            if words[:1] == ["DATA"]:
                break
        header_bytes = fh.tell()
        kind = (fields.get("DATA") or [""])[0]
        if not kind or "POINTS" not in fields:
            raise InputError("not a PCD file (no POINTS / DATA header lines)", path=str(p))
        try:
            n = int(fields["POINTS"][0])
            point_bytes = sum(int(s) * int(c) for s, c in zip(fields.get("SIZE", []), fields.get("COUNT", fields.get("SIZE", []))))
        except (ValueError, IndexError):
            raise InputError("bad PCD header (POINTS / SIZE / COUNT)", path=str(p)) from None
        if kind == "ascii":
            rows, bad = 0, None
            for ln in fh:
                if not ln.strip():
                    continue
                if rows < 3 and bad is None:  # Open3D reads a non-numeric token as 0: refuse instead
                    try:
                        [float(w) for w in ln.split()]
                    except ValueError:
                        bad = ln.decode("ascii", "replace").strip()[:60]
                rows += 1
            if bad is not None:
                raise InputError(f"PCD data row is not numbers: {bad!r}", path=str(p))
            if rows < n:
                raise InputError(f"truncated PCD: header declares {n} points, file holds {rows} rows", path=str(p))
        elif kind == "binary" and p.stat().st_size < header_bytes + n * point_bytes:
            raise InputError(f"truncated PCD: {n} points need {header_bytes + n * point_bytes} bytes", path=str(p))
    cloud = _read_o3d_cloud(p)
    vp = fields.get("VIEWPOINT")
    if vp and len(vp) >= 3:
        try:
            origin = [float(v) for v in vp[:3]]
        except ValueError:
            origin = None
        if origin is not None and all(np.isfinite(origin)):
            # the sensor position in the cloud's frame (PCL writes the acquisition viewpoint here)
            cloud = replace(cloud, meta={**cloud.meta, "viewpoint": origin})
    return cloud


def _read_ply_points(p: Path) -> PointCloud:
    """Vertices of a PLY (ascii or binary) with their normals and colors.

    Read directly with numpy when the vertex element comes first and has only scalar
    properties (the usual layout); the size is checked, so a truncated file is an error rather
    than a cloud padded with zeros. Other layouts go through Open3D, with a count check."""
    h = _ply_header(p)
    els = h["elements"]
    vert = next((e for e in els if e[0] == "vertex"), None)
    if vert is None or vert[1] == 0:
        raise InputError("PLY declares no vertices", path=str(p))
    name, n, props = vert
    if not any(pn == "x" for pn, _ in props):
        raise InputError("PLY vertices have no x/y/z properties", path=str(p))
    if els[0][0] == "vertex" and all(t is not None for _, t in props):
        if h["format"] == "ascii":
            try:
                with open(p, "rb") as fh:
                    fh.seek(h["header_bytes"])
                    data = np.loadtxt(fh, dtype=np.float64, max_rows=n, ndmin=2)
            except ValueError as exc:
                raise InputError(f"bad ASCII PLY vertex data: {str(exc).splitlines()[0][:200]}", path=str(p)) from None
            if data.shape[0] != n or data.shape[1] < len(props):
                raise InputError(f"truncated PLY: header declares {n} vertices, file holds {data.shape[0]}", path=str(p))
            cols = {pn: data[:, i] for i, (pn, _) in enumerate(props)}
        else:
            end = "<" if h["format"] == "binary_little_endian" else ">"
            dt = np.dtype([(pn, end + t) for pn, t in props])
            need = h["header_bytes"] + n * dt.itemsize
            size = p.stat().st_size
            if size < need:
                raise InputError(f"truncated PLY: {n} vertices need {need} bytes, file has {size}", path=str(p))
            arr = np.fromfile(p, dtype=dt, count=n, offset=h["header_bytes"])
            cols = {pn: arr[pn] for pn, _ in props}
        xyz, normals, colors = _ply_columns([pn for pn, _ in props], cols)
        return _finite(xyz, colors, normals, str(p))
    cloud = _read_o3d_cloud(p)
    if cloud.meta["n_read"] != n:
        raise InputError(f"truncated PLY: header declares {n} vertices, {cloud.meta['n_read']} read", path=str(p))
    return cloud


_NUM = re.compile(r"^[\s,;]*[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|nan|inf)", re.IGNORECASE)


def _read_ascii(p: Path) -> PointCloud:
    """XYZ / PTS / CSV-like text: x y z [then colors, normals or intensity], any of ' ,;\\t'."""
    with open(p, "r", encoding="utf-8", errors="replace") as fh:
        head = [fh.readline() for _ in range(50)]
    header_names: list[str] | None = None
    skip = 0
    for line in head:
        s = line.strip()
        if not s or s.startswith(("#", "//")):
            skip += 1
            continue
        if not _NUM.match(s):  # a header line of names
            header_names = [w.strip().lower() for w in re.split(r"[\s,;]+", s) if w.strip()]
            skip += 1
            continue
        toks = re.split(r"[\s,;]+", s)
        if len(toks) == 1 and p.suffix.lower() == ".pts":  # PTS point count line
            skip += 1
            continue
        break
    first = next((ln for ln in head[skip:] if ln.strip()), "")
    delim = "," if "," in first else (";" if ";" in first else None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": reported below
            data = np.loadtxt(p, delimiter=delim, skiprows=skip, comments=("#", "//"), ndmin=2, dtype=np.float64)
    except (ValueError, IndexError) as exc:
        raise InputError(f"cannot parse as numeric text: {str(exc).splitlines()[0][:200]}", path=str(p)) from None
    if data.size == 0:
        raise InputError("no points could be read", path=str(p))
    if data.shape[1] < 3:
        raise InputError(f"need at least 3 columns (x y z), found {data.shape[1]}", path=str(p))
    xyz = data[:, :3]
    colors = normals = None
    names = header_names or []
    idx = {n: i for i, n in enumerate(names)}

    def cols(*cands):
        for group in cands:
            if all(c in idx for c in group):
                return data[:, [idx[c] for c in group]]
        return None

    if names:
        xyz = cols(("x", "y", "z"), ("//x", "y", "z")) if cols(("x", "y", "z"), ("//x", "y", "z")) is not None else xyz
        colors = cols(("r", "g", "b"), ("red", "green", "blue"))
        normals = cols(("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
    else:
        extra = data[:, 3:]
        if p.suffix.lower() == ".pts" and extra.shape[1] >= 4:  # x y z intensity r g b
            colors = extra[:, 1:4]
        elif extra.shape[1] >= 6:  # x y z nx ny nz r g b  or  x y z r g b nx ny nz
            a, b = extra[:, :3], extra[:, 3:6]
            if np.allclose(np.linalg.norm(a, axis=1), 1, atol=1e-2):
                normals, colors = a, b
            else:
                colors, normals = a, b
        elif extra.shape[1] >= 3:
            a = extra[:, :3]
            if np.allclose(np.linalg.norm(a, axis=1), 1, atol=1e-2):
                normals = a
            else:
                colors = a
    if colors is not None:
        colors = colors / 255.0 if np.nanmax(colors) > 1.0 else colors
        colors = np.clip(colors, 0, 1)
    return _finite(xyz, colors, normals, str(p))


def _read_npy(p: Path) -> PointCloud:
    try:
        a = np.load(p, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for corrupt files
        raise InputError(f"cannot read .npy: {exc}", path=str(p)) from None
    if a.ndim != 2 or a.shape[1] < 3:
        raise InputError(f"expected an (N, 3) array, got shape {a.shape}", path=str(p))
    return _finite(a[:, :3], None, None, str(p))


# ----------------------------------------------------------------------------- mesh readers
def _read_trimesh(p: Path) -> Mesh:
    import trimesh

    step = p.suffix.lower() in (".step", ".stp")
    if step:
        try:
            import cascadio  # noqa: F401  (trimesh's STEP loader)
        except ImportError:
            raise InputError("reading STEP needs the package 'cascadio' (pip install cascadio)", path=str(p)) from None
    try:
        m = trimesh.load(str(p), force="mesh", process=True, validate=False)
    except Exception as exc:  # trimesh raises many types on bad input
        raise InputError(f"cannot read mesh: {exc}", path=str(p)) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise InputError("no triangles could be read", path=str(p))
    v = np.asarray(m.vertices, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise InputError("mesh has NaN or infinite vertices", path=str(p))
    colors = None
    try:
        vc = getattr(m.visual, "vertex_colors", None)
        if vc is not None and len(vc) == len(v) and m.visual.kind == "vertex":
            colors = np.asarray(vc[:, :3], dtype=np.float64) / 255.0
    except Exception:  # visuals are optional
        colors = None
    if step:  # cascadio tessellates in metres; weld the per-face patches so edges are shared
        m.merge_vertices(digits_vertex=9)
        v = np.asarray(m.vertices, dtype=np.float64)
    return Mesh(v, np.asarray(m.faces, dtype=np.int64), str(p), colors, "m" if step else None)


_POINT_READERS = {
    ".ply": _read_ply_points,
    ".pcd": _read_pcd,
    ".npy": _read_npy,
    **{ext: _read_ascii for ext in (".xyz", ".xyzn", ".xyzrgb", ".pts", ".csv", ".txt", ".asc")},
}
_MESH_READERS = {ext: _read_trimesh for ext in MESH_FORMATS}


def load(path: str | os.PathLike) -> PointCloud | Mesh:
    """Read a file as what it holds: a :class:`Mesh` when it has triangles, else a :class:`PointCloud`."""
    p = _check_file(path)
    ext = p.suffix.lower()
    if ext == ".ply":
        return _read_trimesh(p) if ply_has_faces(p) else _read_ply_points(p)
    if ext in _MESH_READERS:
        return _MESH_READERS[ext](p)
    if ext in _POINT_READERS:
        return _POINT_READERS[ext](p)
    supported = sorted(set(POINT_FORMATS) | set(MESH_FORMATS))
    raise InputError(f"unknown format '{ext or '(no extension)'}'; supported: {', '.join(supported)}", path=str(p))


def load_points(path: str | os.PathLike) -> PointCloud:
    """Read a file as points. A mesh gives its vertices (use :func:`load` and
    :meth:`Mesh.sample_points` for an area-uniform sampling)."""
    g = load(path)
    if isinstance(g, Mesh):
        used = np.unique(g.faces)
        return PointCloud(g.vertices[used], None if g.vertex_colors is None else g.vertex_colors[used], None, g.name)
    return g


def load_mesh(path: str | os.PathLike) -> Mesh:
    g = load(path)
    if not isinstance(g, Mesh):
        raise InputError("file holds points, not a triangle mesh", path=str(path))
    return g


# ----------------------------------------------------------------------------- writers
def save_points(path: str | os.PathLike, cloud: PointCloud) -> None:
    """Write a cloud as PLY (binary) or PCD, keeping colors and normals."""
    from ._o3d import cloud as to_o3d
    from ._o3d import o3d

    p = Path(path)
    ext = p.suffix.lower()
    if ext in (".xyz", ".txt", ".csv", ".asc"):
        sep = "," if ext == ".csv" else " "
        cols = [cloud.points] + ([cloud.normals] if cloud.normals is not None else [])
        np.savetxt(p, np.hstack(cols), fmt="%.9g", delimiter=sep)
        return
    if ext not in (".ply", ".pcd"):
        raise InputError(f"cannot write format '{ext}'; use .ply, .pcd or .xyz", path=str(p))
    pc = to_o3d(cloud.points, cloud.normals)
    if cloud.colors is not None:
        pc.colors = o3d().utility.Vector3dVector(cloud.colors)
    if not o3d().io.write_point_cloud(str(p), pc, write_ascii=False):
        raise InputError("could not write file", path=str(p))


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
    try:
        tm.export(str(p))
    except OSError as exc:
        raise InputError(f"could not write file ({exc.strerror or exc})", path=str(p)) from None
