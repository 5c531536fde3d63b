"""PCD (ascii, binary, binary_compressed) through Open3D, after checking the header's promises,
with the sensor viewpoint the file records."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.io.common import longest_line_ok, read_o3d_cloud, time_field


def read_pcd(p: Path) -> PointCloud:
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
            point_bytes = sum(
                int(s) * int(c) for s, c in zip(fields.get("SIZE", []), fields.get("COUNT", fields.get("SIZE", [])))
            )
        except (ValueError, IndexError):
            raise InputError("bad PCD header (POINTS / SIZE / COUNT)", path=str(p)) from None
        if kind == "ascii":
            longest_line_ok(p, header_bytes)
            rows, bad = 0, None
            for ln in fh:
                if not ln.strip():
                    continue
                if rows < 3 and bad is None:  # Open3D reads a non-numeric token as 0: refuse instead
                    try:
                        [float(w) for w in ln.split()]
                    except ValueError:
                        bad = rows + 1
                rows += 1
            if bad is not None:
                raise InputError(f"PCD data row {bad} is not numbers", path=str(p))
            if rows < n:
                raise InputError(f"truncated PCD: header declares {n} points, file holds {rows} rows", path=str(p))
        elif kind == "binary" and p.stat().st_size < header_bytes + n * point_bytes:
            raise InputError(f"truncated PCD: {n} points need {header_bytes + n * point_bytes} bytes", path=str(p))
    times = _times(p, fields, header_bytes, kind, n)
    cloud = read_o3d_cloud(p, None if times is None else {"times": times})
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


def _times(p: Path, fields: dict, header_bytes: int, kind: str, n: int):
    """The per-point time column of an ascii or binary PCD (a LiDAR's, for deskewing), or None (no such field,
    a compressed body, a header that does not describe the rows)."""
    names = list(fields.get("FIELDS", []))
    tf = time_field(names)
    if tf is None or kind not in ("ascii", "binary"):
        return None
    sizes, types = fields.get("SIZE", []), fields.get("TYPE", [])
    counts = fields.get("COUNT", ["1"] * len(names))
    try:
        spec = [
            (f"f{i}", {"F": "f", "U": "u", "I": "i"}[t.upper()] + s, int(c))
            for i, (s, t, c) in enumerate(zip(sizes, types, counts))
        ]
        at = names.index(tf)
        if len(spec) != len(names) or spec[at][2] != 1:
            return None
        if kind == "binary":
            rec = np.fromfile(
                p,
                dtype=np.dtype([(a, "<" + b, (c,)) if c > 1 else (a, "<" + b) for a, b, c in spec]),
                count=n,
                offset=header_bytes,
            )
            return np.asarray(rec[f"f{at}"], np.float64) if len(rec) == n else None
        with open(p, "rb") as fh:
            fh.seek(header_bytes)
            col = np.loadtxt(fh, dtype=np.float64, usecols=sum(c for _, _, c in spec[:at]), max_rows=n, ndmin=1)
        return col if len(col) == n else None
    except (KeyError, ValueError, TypeError):
        return None
