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


@nb.njit(cache=True, inline="always")
def _cross_rows(M, lam):
    """The largest of the three cross products of the rows of M - lam I, and its squared norm: the eigenvector
    of ``lam`` (its direction), where lam is simple."""
    r0 = (M[0, 0] - lam, M[0, 1], M[0, 2])
    r1 = (M[0, 1], M[1, 1] - lam, M[1, 2])
    r2 = (M[0, 2], M[1, 2], M[2, 2] - lam)
    best, bx, by, bz = -1.0, 0.0, 0.0, 0.0
    for a, b in ((r0, r1), (r0, r2), (r1, r2)):
        cx, cy, cz = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
        n2 = cx * cx + cy * cy + cz * cz
        if n2 > best:
            best, bx, by, bz = n2, cx, cy, cz
    return best, bx, by, bz


@nb.njit(cache=True)
def smallest3(M, A, V, w):
    """(smallest eigenvalue, its unit eigenvector's x, y, z, the trace) of the symmetric 3 x 3 ``M``, what a
    plane fit needs. The eigenvalue in closed form (Smith's trigonometric solution), the vector as a cross
    product of two rows of M - lam I, the value again as its Rayleigh quotient; where the two smallest
    eigenvalues are within 1 % of the spread (the cross product loses digits), :func:`eigh3` instead (``A``,
    ``V``, ``w``: its scratch). 0.1 against 0.37 us a matrix."""
    tr = M[0, 0] + M[1, 1] + M[2, 2]
    q = tr / 3.0
    p1 = M[0, 1] * M[0, 1] + M[0, 2] * M[0, 2] + M[1, 2] * M[1, 2]
    b0, b1, b2 = M[0, 0] - q, M[1, 1] - q, M[2, 2] - q
    p = np.sqrt((b0 * b0 + b1 * b1 + b2 * b2 + 2.0 * p1) / 6.0)
    if p > 0.0:
        det = b0 * (b1 * b2 - M[1, 2] * M[1, 2]) - M[0, 1] * (M[0, 1] * b2 - M[1, 2] * M[0, 2])
        det += M[0, 2] * (M[0, 1] * M[1, 2] - b1 * M[0, 2])
        r = min(1.0, max(-1.0, det / (2.0 * p * p * p)))
        lam = q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0943951023931957)  # the smallest of the three
        n2, x, y, z = _cross_rows(M, lam)
        # |cross| ~ (l2 - l1)(l3 - l1), against the spread's square (3p)^2: a simple smallest eigenvalue
        if n2 > (1e-2 * 9.0 * p * p) ** 2:
            s = 1.0 / np.sqrt(n2)
            x, y, z = x * s, y * s, z * s
            mx = M[0, 0] * x + M[0, 1] * y + M[0, 2] * z
            my = M[0, 1] * x + M[1, 1] * y + M[1, 2] * z
            mz = M[0, 2] * x + M[1, 2] * y + M[2, 2] * z
            return x * mx + y * my + z * mz, x, y, z, tr
    eigh3(M, A, V, w)
    return w[0], V[0, 0], V[1, 0], V[2, 0], tr
