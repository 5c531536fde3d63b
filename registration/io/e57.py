"""E57 (ASTM E2807) through pye57: every scan in the file with its pose, colours and intensity.

A scan's points are stored in its own frame with a pose (rotation quaternion and translation) to
the file's frame. :func:`read_e57_scans` gives each scan in its own frame with that pose;
:func:`read_e57` gives the whole file as one cloud in the file's frame, as viewers show it. Each
scan's record count is checked against what the file's bytes can hold (its fields' bit widths)
before a buffer is made, and records are read in chunks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.io.common import finite

CHUNK = 1_000_000
MAX_POINTS = 2_000_000_000
XYZ = ("cartesianX", "cartesianY", "cartesianZ")
SPHERICAL = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
RGB = ("colorRed", "colorGreen", "colorBlue")


@dataclass(frozen=True, eq=False)
class StoredScan:
    """One scan of a multi-scan file: its points in its own frame and its stored pose to the file's
    frame (None when the file gives none)."""

    cloud: PointCloud
    pose: NDArray[np.float64] | None


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0][:120] if text else type(exc).__name__).rstrip(".")


def _open(p: Path):
    import pye57

    try:
        return pye57.E57(str(p))
    except Exception as exc:  # libE57 raises E57Exception (RuntimeError) on a bad signature, length or XML
        raise InputError(f"not a readable E57 file ({_why(exc)})", path=str(p)) from None


def _bits(node) -> float:
    """Bits a record of this field takes at least in the file (libE57 bit-packs integers to their range)."""
    from pye57 import libe57

    t = node.type()
    if t == libe57.E57_FLOAT:
        return 64.0 if libe57.FloatNode(node).precision() == libe57.E57_DOUBLE else 32.0
    if t == libe57.E57_INTEGER:
        n = libe57.IntegerNode(node)
    elif t == libe57.E57_SCALED_INTEGER:
        n = libe57.ScaledIntegerNode(node)
    else:
        return 0.0
    span = int(n.maximum()) - int(n.minimum())
    return float(math.ceil(math.log2(span + 1))) if span > 0 else 0.0


def _check_count(p: Path, header, index: int) -> int:
    from pye57 import libe57

    n = int(header.point_count)
    if n > MAX_POINTS:
        raise InputError(f"scan {index} claims {n:,} points, more than ScanQC reads ({MAX_POINTS:,})", path=str(p))
    proto = libe57.StructureNode(header.points.prototype())
    bits = sum(_bits(proto.get(k)) for k in range(proto.childCount()))
    if n * bits / 8 > p.stat().st_size:
        raise InputError(
            f"scan {index} claims {n:,} points but the file's {p.stat().st_size:,} bytes cannot hold them (truncated?)",
            path=str(p),
        )
    return n


def _color_max(header) -> float:
    """The colour fields' full scale: their integer range in the prototype (255 for 8-bit)."""
    from pye57 import libe57

    node = libe57.StructureNode(header.points.prototype()).get("colorRed")
    if node.type() == libe57.E57_INTEGER:
        return float(max(libe57.IntegerNode(node).maximum(), 1))
    return 1.0 if node.type() == libe57.E57_FLOAT else 255.0


def _pose(header) -> NDArray[np.float64] | None:
    if not header.has_pose():
        return None
    T = np.eye(4)
    T[:3, :3] = np.asarray(header.rotation_matrix, dtype=np.float64)
    T[:3, 3] = np.asarray(header.translation, dtype=np.float64)
    return T


def _read_fields(e, header, fields: list[str], n: int) -> dict[str, NDArray]:
    """The fields' records in chunks of CHUNK (no buffer of the header's count is made up front)."""
    from pye57 import libe57

    bufs = libe57.VectorSourceDestBuffer()
    arrays = {}
    for f in fields:
        arrays[f], b = e.make_buffer(f, min(n, CHUNK))
        bufs.append(b)
    out = {f: [] for f in fields}
    reader = header.points.reader(bufs)
    try:
        got = 0
        while got < n and (k := reader.read()) > 0:
            for f in fields:
                out[f].append(arrays[f][:k].copy())
            got += k
    finally:
        reader.close()
    if got != n:
        raise InputError(f"scan claims {n:,} points but {got:,} could be read (truncated?)", path=None)
    return {f: np.concatenate(v) if v else np.zeros(0) for f, v in out.items()}


def _scan(p: Path, e, index: int) -> StoredScan:
    header = e.get_header(index)
    n = _check_count(p, header, index)
    if n == 0:
        raise InputError(f"scan {index} holds no points", path=str(p))
    have = set(header.point_fields)
    if set(XYZ) <= have:
        geo = list(XYZ)
    elif set(SPHERICAL) <= have:
        geo = list(SPHERICAL)
    else:
        raise InputError(f"scan {index} has neither cartesian nor spherical coordinates", path=str(p))
    extra = [f for f in (*RGB, "intensity", "cartesianInvalidState", "sphericalInvalidState") if f in have]
    try:
        d = _read_fields(e, header, geo + extra, n)
    except InputError as exc:
        raise InputError(f"scan {index}: {exc.reason}", path=str(p)) from None
    except Exception as exc:  # a damaged binary section (checksum, packet) mid-read
        raise InputError(f"scan {index}'s points could not be decoded ({_why(exc)})", path=str(p)) from None
    if geo[0] == "cartesianX":
        P = np.column_stack([d[f] for f in XYZ]).astype(np.float64)
    else:
        r, az, el = (np.asarray(d[f], np.float64) for f in SPHERICAL)
        P = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)])
    valid = np.ones(n, bool)
    for f in ("cartesianInvalidState", "sphericalInvalidState"):
        if f in d:
            valid &= np.asarray(d[f]) == 0
    if not valid.any():
        raise InputError(f"scan {index} holds no valid points", path=str(p))
    C = (
        np.column_stack([d[f] for f in RGB]).astype(np.float64)[valid] / _color_max(header)
        if set(RGB) <= set(d)
        else None
    )
    cloud = finite(P[valid], C, None, f"{p}#{index}" if e.scan_count > 1 else str(p))
    inten = np.asarray(d["intensity"], np.float32)[valid] if "intensity" in d else None
    cloud.meta.update(
        {
            "format": "e57",
            "scan_index": index,
            "scan_name": _name(header, index),
            "intensity": inten if inten is not None and len(inten) == len(cloud) else None,
        }
    )
    return StoredScan(cloud, _pose(header))


def _name(header, index: int) -> str:
    try:
        return str(header["name"].value())
    except Exception:  # the name is optional in E57
        return f"scan {index}"


def read_e57_scans(path: Path) -> list[StoredScan]:
    """Every scan of the file in its own frame, with its stored pose (or None)."""
    p = Path(path)
    e = _open(p)
    try:
        if e.scan_count == 0:
            raise InputError("holds no scans", path=str(p))
        return [_scan(p, e, k) for k in range(e.scan_count)]
    finally:
        e.close()


def read_e57(path: Path) -> PointCloud:
    """The whole file as one cloud in its own frame (each scan moved by its pose)."""
    scans = read_e57_scans(path)
    return merge_scans(scans, str(path), "e57")


def merge_scans(scans: list[StoredScan], name: str, fmt: str) -> PointCloud:
    from scanqc.registration.transforms import apply

    pts = [s.cloud.points if s.pose is None else apply(s.pose, s.cloud.points) for s in scans]
    cols = [s.cloud.colors for s in scans]
    C = np.vstack(cols) if all(c is not None for c in cols) else None
    inten = [s.cloud.meta.get("intensity") for s in scans]
    I = np.concatenate(inten) if all(i is not None for i in inten) else None
    meta = {"format": fmt, "scans": len(scans), "intensity": I, "posed_scans": sum(s.pose is not None for s in scans)}
    return PointCloud(np.vstack(pts), C, None, name, meta)
