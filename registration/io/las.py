"""LAS and LAZ (ASPRS point data; LAZ through laspy's lazrs backend).

Coordinates are the file's scaled integers times its scale plus its offset, in float64, so a
survey frame millions of metres from the origin keeps the file's own resolution; the scale and
offset go in ``meta`` (``las_scale``, ``las_offset``) and a LAS/LAZ written from such a cloud
reuses them. Colours (16-bit) and intensity are kept. The header's point count is checked against
the file's size before anything is read, and the points are decoded in chunks, so a lying or
truncated file is refused with what it holds, never by allocating what its header claims."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.io.common import finite

# laspy logs a decoding error before raising it; the error is ours to report (with the file's name),
# so its record must reach neither the application's handlers nor Python's last-resort one
logging.getLogger("laspy").addHandler(logging.NullHandler())
logging.getLogger("laspy").propagate = False

CHUNK = 2_000_000
MAX_POINTS = 2_000_000_000
# a LAZ chunk of identical points still costs a few bytes a point; no real file compresses further
MIN_LAZ_BYTES_PER_POINT = 0.05


def _header(p: Path):
    import laspy

    try:
        reader = laspy.open(str(p))
    except Exception as exc:  # laspy raises its own errors, ValueError and OSError on bad headers
        raise InputError(f"not a readable LAS/LAZ file ({_why(exc)})", path=str(p)) from None
    return reader


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0][:120] if text else type(exc).__name__).rstrip(".")


def _check_count(p: Path, header) -> int:
    n = int(header.point_count)
    size = p.stat().st_size
    if n <= 0:
        raise InputError("holds no points (its header says 0)", path=str(p))
    if n > MAX_POINTS:
        raise InputError(f"header claims {n:,} points, more than ScanQC reads ({MAX_POINTS:,})", path=str(p))
    body = size - int(header.offset_to_point_data)
    need = n * int(header.point_format.size) if not header.are_points_compressed else n * MIN_LAZ_BYTES_PER_POINT
    if body < need:
        raise InputError(
            f"header claims {n:,} points but the file's {size:,} bytes cannot hold them (truncated?)", path=str(p)
        )
    return n


def read_las(path: Path) -> PointCloud:
    p = Path(path)
    with _header(p) as reader:
        h = reader.header
        n = _check_count(p, h)
        dims = set(h.point_format.dimension_names)
        has_rgb = {"red", "green", "blue"} <= dims
        has_time = "gps_time" in dims
        pts, cols, inten, times, got = [], [], [], [], 0
        try:
            for chunk in reader.chunk_iterator(CHUNK):
                if len(chunk) == 0:
                    break
                got += len(chunk)
                pts.append(
                    np.column_stack(
                        [
                            np.asarray(chunk.x, np.float64),
                            np.asarray(chunk.y, np.float64),
                            np.asarray(chunk.z, np.float64),
                        ]
                    )
                )
                if has_rgb:
                    cols.append(np.column_stack([chunk.red, chunk.green, chunk.blue]).astype(np.float64))
                inten.append(np.asarray(chunk.intensity, np.float32))
                if has_time:
                    times.append(np.asarray(chunk.gps_time, np.float64))
                if got > n:
                    break
        except Exception as exc:  # lazrs / laspy decoding errors on a damaged body
            raise InputError(
                f"points could not be decoded after {got:,} of {n:,}: truncated or damaged ({_why(exc)})", path=str(p)
            ) from None
    if got != n:
        raise InputError(f"header claims {n:,} points but the file holds {got:,} (truncated?)", path=str(p))
    P = np.vstack(pts)
    C = None
    if has_rgb:
        C = np.vstack(cols)
        C = C / (65535.0 if C.max() > 255 else 255.0) if C.max() > 0 else None
    extra = {"times": np.concatenate(times)} if has_time else None  # GPS time a point: a LiDAR sweep's deskewing
    cloud = finite(P, C, None, str(p), extra)  # scaled integers are finite unless the header's scale is not
    I = np.concatenate(inten)
    cloud.meta.update(
        {
            "format": "laz" if h.are_points_compressed else "las",
            "las_scale": [float(s) for s in h.scales],
            "las_offset": [float(o) for o in h.offsets],
            "intensity": I if len(I) == len(cloud) else None,
            "las_point_format": int(h.point_format.id),
        }
    )
    return cloud


def write_las(path: Path, cloud: PointCloud) -> None:
    """Write LAS or LAZ (by extension), point format 2 with colours else 0, with the cloud's own
    scale and offset when it came from such a file (else 0.1 mm and the floor of its minimum)."""
    import laspy

    P = cloud.points
    scale = np.asarray(cloud.meta.get("las_scale") or [1e-4] * 3, dtype=np.float64)
    offset = np.asarray(cloud.meta.get("las_offset") or np.floor(P.min(0)), dtype=np.float64)
    fits = lambda o, s: bool(np.all(np.abs(P - o).max(0) / s < 2**31 - 2))  # noqa: E731
    if not fits(offset, scale):  # moved far from the file's own frame (an aligned copy): a new offset
        offset = np.floor(P.min(0))
    while not fits(offset, scale):  # then the integers must still fit: coarsen the scale tenfold
        scale = scale * 10
    fmt = 2 if cloud.colors is not None else 0
    header = laspy.LasHeader(point_format=fmt, version="1.2")
    header.scales, header.offsets = scale, offset
    las = laspy.LasData(header)
    las.x, las.y, las.z = P[:, 0], P[:, 1], P[:, 2]
    if cloud.colors is not None:
        c = np.clip(np.rint(cloud.colors * 65535), 0, 65535).astype(np.uint16)
        las.red, las.green, las.blue = c[:, 0], c[:, 1], c[:, 2]
    inten = cloud.meta.get("intensity")
    if inten is not None and len(inten) == len(P):
        las.intensity = np.clip(np.rint(np.asarray(inten, np.float64)), 0, 65535).astype(np.uint16)
    las.write(str(path), do_compress=Path(path).suffix.lower() == ".laz")
