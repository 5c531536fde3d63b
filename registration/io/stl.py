"""Binary STL read without trimesh (its import, ~0.4 s beyond SciPy, was most of reading a CAD part).

A binary STL is an 80-byte header, a uint32 triangle count and 50 bytes a triangle (a normal, three
float32 corners, two attribute bytes); it is taken as binary exactly when its size is
84 + 50 x count, as trimesh decides. Corners are welded as trimesh's ``process=True`` welds them
(the same coordinates to 8 decimals are one vertex; vertices in order of first use), so the mesh is
the one trimesh gave, vertex for vertex. Anything else (ASCII STL) is left to trimesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh

RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attributes", "<u2")])
DIGITS = 8  # trimesh's tol.merge (1e-8): corners equal to 8 decimals are one vertex


def is_binary(p: Path) -> bool:
    """Whether the file's size is exactly what its triangle count says (84 + 50 x count)."""
    size = p.stat().st_size
    if size < 84:
        return False
    with open(p, "rb") as f:
        f.seek(80)
        count = int(np.frombuffer(f.read(4), "<u4")[0])
    return size == 84 + RECORD.itemsize * count


def read_binary_stl(p: Path) -> Mesh:
    """The triangles of a binary STL (:func:`is_binary`) as a welded :class:`Mesh`; refuses one
    without triangles or with a corner that is not a finite number."""
    blob = np.fromfile(p, dtype=RECORD, offset=84)
    if len(blob) == 0:
        raise InputError("no triangles could be read", path=str(p))
    corners = blob["corners"].reshape(-1, 3).astype(np.float64)
    if not np.all(np.isfinite(corners)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(blob["corners"].reshape(len(blob), 9)), axis=1)))
        raise InputError(f"{bad} of {len(blob)} triangles have NaN or infinite corners", path=str(p))
    vertices, faces = weld(corners)
    return Mesh(vertices, faces, str(p), None, None)


def weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3 F, 3) triangle corners to (vertices, (F, 3) faces): corners equal to :data:`DIGITS`
    decimals become one vertex (its first corner's coordinates), numbered in order of first use."""
    keys = np.round(corners * 10.0**DIGITS).astype(np.int64)
    order = np.lexsort(keys.T[::-1])
    k = keys[order]
    new = np.ones(len(k), bool)
    new[1:] = np.any(k[1:] != k[:-1], axis=1)
    group = np.cumsum(new) - 1  # sorted position -> its group
    first = np.full(int(group[-1]) + 1, len(k), np.int64)
    np.minimum.at(first, group, order)  # each group's first corner in file order
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))  # groups numbered by first use
    of_corner = np.empty(len(k), np.int64)
    of_corner[order] = rank[group]
    return corners[np.sort(first)], of_corner.reshape(-1, 3)
