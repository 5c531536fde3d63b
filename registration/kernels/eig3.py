"""Eigen-decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations (compiled, numba, inlined into
the callers' loops): as exact as LAPACK's ``eigh`` (each sweep squares the off-diagonal's size; it stops at
the rounding level) without a LAPACK call per matrix, which cost M3C2's ball normals 5 microseconds a core point.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)


@nb.njit(cache=True, inline="always")
def _rotate(A, V, p, q):
    """One Jacobi rotation zeroing A[p, q] (A symmetric, updated in place; V accumulates the rotations)."""
    apq = A[p, q]
    if apq == 0.0:
        return
    theta = (A[q, q] - A[p, p]) / (2.0 * apq)
    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    for k in range(3):  # columns p, q of A
        akp, akq = A[k, p], A[k, q]
        A[k, p], A[k, q] = c * akp - s * akq, s * akp + c * akq
    for k in range(3):  # rows p, q
        apk, aqk = A[p, k], A[q, k]
        A[p, k], A[q, k] = c * apk - s * aqk, s * apk + c * aqk
    for k in range(3):
        vkp, vkq = V[k, p], V[k, q]
        V[k, p], V[k, q] = c * vkp - s * vkq, s * vkp + c * vkq


@nb.njit(cache=True)
def eigh3(M, A, V, w):
    """Eigenvalues ``w`` (ascending) and eigenvectors (the columns of ``V``) of the symmetric 3 x 3 ``M``;
    ``A`` is scratch (3 x 3). Written in place, nothing allocated (the callers loop over millions)."""
    for i in range(3):
        for j in range(3):
            A[i, j] = M[i, j]
            V[i, j] = 1.0 if i == j else 0.0
    scale = abs(A[0, 0]) + abs(A[1, 1]) + abs(A[2, 2]) + abs(A[0, 1]) + abs(A[0, 2]) + abs(A[1, 2])
    for _ in range(50):
        off = abs(A[0, 1]) + abs(A[0, 2]) + abs(A[1, 2])
        if off <= 1e-300 or off <= 1e-17 * scale:
            break
        _rotate(A, V, 0, 1)
        _rotate(A, V, 0, 2)
        _rotate(A, V, 1, 2)
    d0, d1, d2 = A[0, 0], A[1, 1], A[2, 2]
    order = (0, 1, 2)
    if d0 <= d1 <= d2:
        order = (0, 1, 2)
    elif d0 <= d2 <= d1:
        order = (0, 2, 1)
    elif d1 <= d0 <= d2:
        order = (1, 0, 2)
    elif d1 <= d2 <= d0:
        order = (1, 2, 0)
    elif d2 <= d0 <= d1:
        order = (2, 0, 1)
    else:
        order = (2, 1, 0)
    for k in range(3):
        w[k] = (d0, d1, d2)[order[k]]
        A[0, k], A[1, k], A[2, k] = V[0, order[k]], V[1, order[k]], V[2, order[k]]
    for i in range(3):
        for k in range(3):
            V[i, k] = A[i, k]
