"""What every reader shares: the file checks, the finite filter, and the plausibility checks that
turn a lying file (a wrong byte order, a count the file cannot hold, garbage) into an
:class:`InputError` that names the file and the kind of problem, never its content."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud

log = logging.getLogger("scanqc.registration.io")

# No real scan has a coordinate this large (a survey grid in micrometres is ~1e13): beyond it the
# numbers are garbage, typically a binary file read with the wrong byte order.
MAX_COORDINATE = 1e15

# Per-point time fields a LiDAR writes (Ouster "t", Velodyne "time", Hesai "timestamp", Livox "offset_time"),
# the first present taken; a reader puts them in ``meta["times"]`` (the sweep's deskewing reads them).
TIME_FIELDS = ("t", "time", "timestamp", "time_offset", "offset_time", "time_stamp")


def time_field(names) -> str | None:
    """The name among ``names`` that holds per-point times, or None."""
    lower = {str(n).lower(): n for n in names}
    return next((lower[f] for f in TIME_FIELDS if f in lower), None)


def check_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    try:
        if not p.exists():
            raise InputError("file does not exist", path=str(p))
        if not p.is_file():
            raise InputError("not a regular file", path=str(p))
        if p.stat().st_size == 0:
            raise InputError("file is empty (0 bytes)", path=str(p))
        if not os.access(p, os.R_OK):
            raise InputError("cannot be read (permission denied)", path=str(p))
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or type(exc).__name__})", path=str(p)) from None
    return p


def finite(cloud_pts, colors, normals, path: str, extra: dict | None = None) -> PointCloud:
    """The finite rows of a read cloud; refuses an empty, all-NaN or implausible one. ``extra``: per-point
    columns (times) kept in ``meta`` for the same rows."""
    pts = np.asarray(cloud_pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError("no points could be read", path=path)
    with np.errstate(invalid="ignore", over="ignore"):
        ok = np.all(np.isfinite(pts), axis=1)
    dropped = int(len(ok) - np.count_nonzero(ok))
    if dropped == len(pts):
        raise InputError(f"all {len(pts)} points are NaN or infinite", path=path)
    if dropped == 0:  # the usual case: no copies of a large cloud
        ok = slice(None)
    kept = pts[ok]
    big = max(float(kept.max()), -float(kept.min()))
    if big > MAX_COORDINATE:
        raise InputError(
            f"coordinates up to {big:.3g} are not plausible (a wrong byte order in the header, or a corrupt file?)",
            path=path,
        )
    if dropped:
        log.warning("%s: dropped %d non-finite points of %d", path, dropped, len(pts))
    pick = lambda a: None if a is None or len(a) != len(pts) else np.asarray(a, np.float64)[ok]  # noqa: E731
    normals = pick(normals)
    if normals is not None and not np.all(np.isfinite(normals)):
        normals = None
    meta = {"dropped_nonfinite": dropped, "n_read": len(pts)}
    meta.update({k: v for k, v in ((k, pick(v)) for k, v in (extra or {}).items()) if v is not None})
    return PointCloud(kept, pick(colors), normals, path, meta)


def read_o3d_cloud(p: Path, extra: dict | None = None) -> PointCloud:
    from scanqc.registration.kernels.o3d import o3d

    pc = o3d().io.read_point_cloud(str(p), remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pc.points)
    if len(pts) == 0:
        raise InputError("no points could be read (corrupt or truncated file?)", path=str(p))
    colors = np.asarray(pc.colors) if pc.has_colors() else None
    normals = np.asarray(pc.normals) if pc.has_normals() else None
    return finite(pts, colors, normals, str(p), extra)


def longest_line_ok(p: Path, data_start: int = 0, *, limit: int = 1 << 20) -> None:
    """Refuse a text file with a line longer than ``limit`` bytes (a point list has short lines;
    parsing one endless line would take many times the file's size in memory)."""
    with open(p, "rb") as fh:
        fh.seek(data_start)
        tail = 0
        while block := fh.read(limit):
            nl = np.flatnonzero(
                np.frombuffer(block, np.uint8) == 10
            )  # the newlines (~1 ms a MB; a split into lines took ~70)
            if len(nl) == 0:
                tail += len(block)
            else:
                if tail + nl[0] > limit:
                    break
                tail = len(block) - int(nl[-1]) - 1
                if len(nl) > 1 and int(np.diff(nl).max()) - 1 > limit:
                    break
            if tail > limit:
                break
        else:
            return
    raise InputError(f"a line longer than {limit // (1 << 20)} MB: not a list of points", path=str(p))
