"""A rigid transform applied to millions of points where they lie (compiled, numba, every core).

:func:`scanqc.registration.transforms.apply_in_place` hands large clouds here: one pass over the rows,
each read and written once (numpy's product needs a block buffer and several passes). Each coordinate
is ``R[k, 0] x + R[k, 1] y + R[k, 2] z + t[k]``, so the result differs from
:func:`scanqc.registration.transforms.apply` only in the last bit or two.
"""

from __future__ import annotations

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(parallel=True, nogil=True, cache=True)
def _move(P, R, t):
    for i in nb.prange(P.shape[0]):
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        P[i, 0] = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
        P[i, 1] = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
        P[i, 2] = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]


def move_rows(P, R, t) -> None:
    """``P[i] = R @ P[i] + t`` for every row of a writable float64 (N, 3) array (a strided view too)."""
    with PARALLEL:  # see _numba_cache.PARALLEL
        _move(P, R, t)
