"""Points rasterised into an image with a depth test, compiled (numba): the report's deviation maps.

A point covers a ``k`` x ``k`` square of pixels centred on it (clipped to the image); a pixel keeps
the point with the largest depth (nearest the viewer) among those covering it, the later one on a
tie. One compiled pass, where numpy needed a sort by depth and every covered pixel as an entry.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True, nogil=True)
def nearest_cover(px, py, depth, k, W, H, winner, zbuf):
    """For each pixel of a W x H image (row-major), the index of the nearest point covering it,
    written into ``winner`` (length W * H, filled with -1 by the caller: -1 stays where no point
    covers), its depth into ``zbuf`` (length W * H). px, py: the points' pixel columns and rows
    (int64); depth: larger is nearer. Allocates nothing (numba's runtime, ~0.3 s to start in a
    process, is not needed)."""
    h = (k - 1) // 2
    for i in range(px.shape[0]):
        z = depth[i]
        for dy in range(k):
            y = min(max(py[i] + dy - h, 0), H - 1)
            for dx in range(k):
                x = min(max(px[i] + dx - h, 0), W - 1)
                j = y * W + x
                if winner[j] < 0 or z >= zbuf[j]:
                    zbuf[j] = z
                    winner[j] = i


def splat_indices(px: np.ndarray, py: np.ndarray, depth: np.ndarray, k: int, W: int, H: int) -> np.ndarray:
    """(H * W,) int64: per pixel, which point is drawn there (-1: none); see :func:`nearest_cover`."""
    px, py = np.ascontiguousarray(px, np.int64), np.ascontiguousarray(py, np.int64)
    depth = np.ascontiguousarray(depth, np.float64)
    if not (len(px) == len(py) == len(depth)):
        raise ValueError("px, py and depth must have one entry per point")
    if k < 1 or W < 1 or H < 1:
        raise ValueError("the square and the image must be at least one pixel")
    winner = np.full(W * H, -1, np.int64)
    nearest_cover(px, py, depth, int(k), int(W), int(H), winner, np.empty(W * H))
    return winner
