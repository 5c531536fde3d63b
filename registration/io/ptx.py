"""PTX (Leica's gridded text export): one or more scans, each a header of columns, rows, the
scanner's position and axes and a 4 x 4 registration matrix, then columns x rows lines of
``x y z intensity [r g b]`` in the scanner's frame ("0 0 0" where the scanner had no return).

The matrix is written transposed (row vector times matrix, translation on its last line), so a
point goes to the file's frame as ``M[:3, :3].T @ p + M[3, :3]``. Each scan's grid size is checked
against the bytes left in the file before it is read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.io.common import finite, longest_line_ok
from scanqc.registration.io.e57 import StoredScan, merge_scans

MIN_LINE = 8  # "0 0 0 0\n": the shortest point line


def _ints(fh, p: Path, what: str) -> int:
    line = fh.readline()
    try:
        v = int(line.split()[0])
    except (ValueError, IndexError):
        raise InputError(f"expected the scan's {what} (an integer), found something else", path=str(p)) from None
    if v <= 0:
        raise InputError(f"the scan's {what} is {v}", path=str(p))
    return v


def _rows(fh, p: Path, k: int, what: str) -> np.ndarray:
    try:
        a = np.loadtxt(fh, max_rows=k, ndmin=2, dtype=np.float64)
    except ValueError:
        raise InputError(f"a line of the {what} is not numbers", path=str(p)) from None
    if len(a) != k:
        raise InputError(f"the {what} ends early (truncated?)", path=str(p))
    return a


def _header(fh, p: Path, index: int) -> np.ndarray:
    """The scanner's position and axes (4 lines of 3 numbers) and the matrix (4 of 4), as 8 x 4."""
    head = np.zeros((8, 4))
    for k in range(8):
        want = 3 if k < 4 else 4
        try:
            v = [float(x) for x in fh.readline().split()]
        except ValueError:
            v = []
        if len(v) < want or not np.all(np.isfinite(v[:want])):
            raise InputError(f"scan {index}'s header is not 4 lines of 3 numbers then 4 lines of 4", path=str(p))
        head[k, :want] = v[:want]
    return head


def _scan(fh, p: Path, index: int, size: int) -> StoredScan:
    cols, rows = _ints(fh, p, "column count"), _ints(fh, p, "row count")
    n = cols * rows
    head = _header(fh, p, index)
    if n * MIN_LINE > size - fh.tell():
        raise InputError(
            f"scan {index} claims {cols} x {rows} = {n:,} points but the file cannot hold them (truncated?)",
            path=str(p),
        )
    a = _rows(fh, p, n, f"points of scan {index}")
    if a.shape[1] < 3:
        raise InputError(f"scan {index}'s point lines have {a.shape[1]} numbers (need x y z)", path=str(p))
    M = head[4:8, :4]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = M[:3, :3].T, M[3, :3]
    hit = np.any(a[:, :3] != 0, axis=1)
    if not hit.any():
        raise InputError(f"scan {index} holds no returns (every point is 0 0 0)", path=str(p))
    C = a[hit, 4:7] / 255.0 if a.shape[1] >= 7 else None
    cloud = finite(a[hit, :3], C, None, f"{p}#{index}")
    cloud.meta.update(
        {
            "format": "ptx",
            "scan_index": index,
            "grid": [cols, rows],
            "intensity": a[hit, 3].astype(np.float32) if a.shape[1] >= 4 else None,
        }
    )
    return StoredScan(cloud, None if np.allclose(T, np.eye(4)) else T)


def read_ptx_scans(path: Path) -> list[StoredScan]:
    """Every scan of the file in the scanner's frame, with its registration matrix as the pose."""
    p = Path(path)
    longest_line_ok(p)
    size = p.stat().st_size
    scans = []
    with open(p, "rb") as fh:
        while True:
            pos = fh.tell()
            if not fh.readline().strip():
                if fh.tell() == pos:
                    break
                continue
            fh.seek(pos)
            scans.append(_scan(fh, p, len(scans), size))
    if not scans:
        raise InputError("holds no scans", path=str(p))
    return scans


def read_ptx(path: Path):
    return merge_scans(read_ptx_scans(path), str(path), "ptx")
