"""PLY: header parsing and the vertices (with normals and colours) of a point PLY. The data the
header declares must really be there, in the byte order it declares."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.io.common import check_file, finite, longest_line_ok, read_o3d_cloud, time_field

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def ply_header(p: Path) -> dict:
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
                    raise InputError("bad PLY element line (its count is not a number)", path=str(p)) from None
            elif words[0] == "property" and elements:
                if words[1] == "list":
                    elements[-1][2].append((words[-1], None))
                elif len(words) >= 3 and words[1] in _PLY_TYPES:
                    elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
                else:
                    raise InputError("unknown PLY property type in the header", path=str(p))
            elif words[0] == "end_header":
                if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
                    raise InputError(
                        "unknown PLY format (ascii, binary_little_endian or binary_big_endian)", path=str(p)
                    )
                return {"format": fmt, "header_bytes": fh.tell(), "elements": elements}
    raise InputError("PLY header too long", path=str(p))


def ply_has_faces(path: str | os.PathLike) -> bool:
    h = ply_header(check_file(path))
    return any(name == "face" and n > 0 for name, n, _ in h["elements"])


def _packed(cols: list) -> np.ndarray | None:
    """Columns that lie side by side as native floats in one record (x y z of most PLYs): one (N, k)
    float64 array read through a strided view of them (no copy for a record of doubles and nothing
    else); None otherwise."""
    first = cols[0]
    if not all(
        isinstance(c, np.ndarray)
        and c.dtype in (np.float64, np.float32)
        and c.dtype.isnative
        and c.dtype == first.dtype
        and c.strides == first.strides
        for c in cols
    ):
        return None
    base, size = first.__array_interface__["data"][0], first.dtype.itemsize
    if any(c.__array_interface__["data"][0] != base + size * k for k, c in enumerate(cols)):
        return None
    view = np.lib.stride_tricks.as_strided(first, shape=(len(first), len(cols)), strides=(first.strides[0], size))
    if first.dtype == np.float64 and first.strides[0] == size * len(cols):
        return view
    return view.astype(np.float64)


def _ply_columns(names: list[str], data: dict) -> tuple:
    def pick(*cands):
        for group in cands:
            if all(c in data for c in group) and (packed := _packed([data[c] for c in group])) is not None:
                return packed
            if all(c in data for c in group):
                out = np.empty((len(data[group[0]]), len(group)), dtype=np.float64)
                with np.errstate(all="ignore"):  # garbage (a wrong byte order) is judged by the caller
                    for k, c in enumerate(group):  # one pass a column, straight from the record view
                        out[:, k] = data[c]
                return out
        return None

    xyz = pick(("x", "y", "z"))
    normals = pick(("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
    colors = pick(("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
    if colors is not None:
        colors = colors / 255.0 if np.nanmax(colors) > 1.0 else colors
    return xyz, normals, colors


def read_ply_points(p: Path) -> PointCloud:
    """Vertices of a PLY (ascii or binary) with their normals and colors.

    Read directly with numpy when the vertex element comes first and has only scalar
    properties (the usual layout); the size is checked, so a truncated file is an error rather
    than a cloud padded with zeros. Other layouts go through Open3D, with a count check."""
    h = ply_header(p)
    els = h["elements"]
    vert = next((e for e in els if e[0] == "vertex"), None)
    if vert is None or vert[1] == 0:
        raise InputError("PLY declares no vertices", path=str(p))
    name, n, props = vert
    if not any(pn == "x" for pn, _ in props):
        raise InputError("PLY vertices have no x/y/z properties", path=str(p))
    if els[0][0] == "vertex" and all(t is not None for _, t in props):
        if h["format"] == "ascii":
            room = p.stat().st_size - h["header_bytes"]
            if n * 2 * len(props) > room + 1:  # every value takes a digit and a separator at least
                raise InputError(
                    f"truncated PLY: header declares {n} vertices, the file can hold at most "
                    f"{room // (2 * len(props))}",
                    path=str(p),
                )
            longest_line_ok(p, h["header_bytes"])
            try:
                with open(p, "rb") as fh:
                    fh.seek(h["header_bytes"])
                    data = np.loadtxt(fh, dtype=np.float64, max_rows=n, ndmin=2)
            except ValueError:
                raise InputError("bad ASCII PLY vertex data (a value is not a number)", path=str(p)) from None
            if data.shape[0] != n or data.shape[1] < len(props):
                raise InputError(
                    f"truncated PLY: header declares {n} vertices, file holds {data.shape[0]}", path=str(p)
                )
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
        tf = time_field(cols)
        extra = {"times": cols[tf]} if tf is not None else {}
        ik = next((k for k in ("intensity", "scalar_intensity", "reflectivity") if k in cols), None)
        if ik is not None:  # a LiDAR's return strength (the odometry's map keeps it)
            extra["intensity"] = cols[ik]
        cloud = finite(xyz, colors, normals, str(p), extra)
        if "intensity" in cloud.meta:
            cloud.meta["intensity"] = cloud.meta["intensity"].astype(np.float32)
        return cloud
    cloud = read_o3d_cloud(p)
    if cloud.meta["n_read"] != n:
        raise InputError(f"truncated PLY: header declares {n} vertices, {cloud.meta['n_read']} read", path=str(p))
    return cloud
