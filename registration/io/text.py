"""Text point lists (XYZ / PTS / CSV-like: x y z, then colours, normals or intensity) and NPY arrays."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.io.common import finite, longest_line_ok

_NUM = re.compile(r"^[\s,;]*[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|nan|inf)", re.IGNORECASE)


def read_ascii(p: Path) -> PointCloud:
    """XYZ / PTS / CSV-like text: x y z [then colors, normals or intensity], any of ' ,;\\t'; NIST's .ds data
    sets (a count line, then x y z rows)."""
    longest_line_ok(p)
    with open(p, encoding="utf-8", errors="replace") as fh:
        head = [fh.readline() for _ in range(50)]
    header_names: list[str] | None = None
    skip = 0
    stated = None  # a count line's number (PTS; NIST's .ds data sets, where it must match)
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
        if len(toks) == 1 and p.suffix.lower() in (".pts", ".ds") and stated is None:  # a point count line
            stated = toks[0]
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
        raise InputError(f"cannot parse as numeric text ({_where(exc)})", path=str(p)) from None
    if data.size == 0:
        raise InputError("no points could be read", path=str(p))
    if data.shape[1] < 3:
        raise InputError(f"need at least 3 columns (x y z), found {data.shape[1]}", path=str(p))
    if p.suffix.lower() == ".ds" and stated != str(len(data)):  # NIST's count line is part of the format
        raise InputError(f"the first line says {stated} points, the file holds {len(data)}", path=str(p))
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
    return finite(xyz, colors, normals, str(p))


def read_npy(p: Path) -> PointCloud:
    try:
        a = np.load(p, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for corrupt files
        raise InputError(f"cannot read .npy ({type(exc).__name__})", path=str(p)) from None
    if a.ndim != 2 or a.shape[1] < 3:
        raise InputError(f"expected an (N, 3) array, got shape {a.shape}", path=str(p))
    return finite(a[:, :3], None, None, str(p))


def _where(exc: Exception) -> str:
    """Where numpy's parser stopped (a line number), never the text it found there."""
    m = re.search(r"(at row \d+|line \d+)", str(exc))
    return f"not numbers {m.group(1)}" if m else "rows are not all numbers with the same count of columns"
