"""Binary PLY records of a coloured scalar map, packed by a compiled (numba) kernel.

A record is x y z (float or double), red green blue (uchar, from a colour table indexed by the
scalar's place in [lo, hi]; a fixed colour beyond that range), the scalar (float) and a flag
(uchar), in a structured block whose dtype is the PLY ``element vertex`` as it lists them
(little-endian, unpadded; further fields are the caller's). numpy's field-by-field assignment and
the colour lookup in array passes took ~0.7 s for ten million points; this pass ~0.1 s.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True)
def pack(P, value, flag, lut, beyond, lo, hi, out):
    """Records of the points P[i] into ``out[i]`` (fields x y z red green blue value flag, in that
    dtype's order); colours from ``lut`` ((N, 3) uint8) at clip(clip((v - lo) / (hi - lo), 0, 1) * N,
    0, N - 1), ``beyond`` outside [lo, hi]: the report's deviation_colors_u8, value for value."""
    nlut = lut.shape[0]
    for i in range(P.shape[0]):
        r = out[i]
        r.x, r.y, r.z = P[i, 0], P[i, 1], P[i, 2]
        v = value[i]
        if v < lo:
            r.red, r.green, r.blue = beyond[0, 0], beyond[0, 1], beyond[0, 2]
        elif v > hi:
            r.red, r.green, r.blue = beyond[1, 0], beyond[1, 1], beyond[1, 2]
        else:
            t = min(max((v - lo) / (hi - lo), 0.0), 1.0)
            c = min(max(np.int64(t * nlut), 0), nlut - 1)
            r.red, r.green, r.blue = lut[c, 0], lut[c, 1], lut[c, 2]
        r.value = v
        r.flag = flag[i]


def record_dtype(double: bool, value: str, flag: str, more=()) -> np.dtype:
    """The records' dtype: x y z (``<f8`` or ``<f4``), red green blue, ``value`` and ``flag`` under
    their PLY names, then ``more`` ((name, type) pairs)."""
    xyz = "<f8" if double else "<f4"
    return np.dtype(
        [
            ("x", xyz),
            ("y", xyz),
            ("z", xyz),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            (value, "<f4"),
            (flag, "u1"),
            *more,
        ]
    )


def pack_records(P, value, flag, lut, beyond, lo: float, hi: float, out: np.ndarray) -> np.ndarray:
    """:func:`pack` of len(P) records into the first rows of ``out`` (a :func:`record_dtype` block);
    returns those rows."""
    if not len(out) >= len(P) == len(value) == len(flag) or np.ndim(P) != 2 or np.shape(P)[1] != 3:
        raise ValueError("pack_records takes (N, 3) points, N values and flags, and a block of at least N rows")
    names = out.dtype.names or ()
    if names[:6] != ("x", "y", "z", "red", "green", "blue") or len(names) < 8:
        raise ValueError("pack_records takes a block of record_dtype (x y z red green blue value flag ...)")
    rows = out[: len(P)]
    view = rows.view(
        np.dtype(
            {
                "names": ["x", "y", "z", "red", "green", "blue", "value", "flag", *names[8:]],
                "formats": [rows.dtype.fields[n][0] for n in names],
                "offsets": [rows.dtype.fields[n][1] for n in names],
                "itemsize": rows.dtype.itemsize,
            }
        )
    )
    pack(
        np.ascontiguousarray(P, dtype=np.float64),
        np.ascontiguousarray(value, dtype=np.float64),
        np.ascontiguousarray(flag, dtype=np.bool_),
        np.ascontiguousarray(lut, dtype=np.uint8),
        np.ascontiguousarray(np.broadcast_to(np.asarray(beyond, dtype=np.uint8).reshape(-1, 3), (2, 3))),
        float(lo),
        float(hi),
        view,
    )
    return rows
