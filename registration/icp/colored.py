"""Colored ICP (Park, Zhou, Koltun, ICCV 2017): point-to-plane plus a colour-gradient term.

Each target point ``q`` (normal ``n``, intensity ``C(q)``) carries a colour gradient ``d`` in its
tangent plane, fitted by least squares to its neighbours' intensities projected onto that plane.
A source point ``p`` moved to ``p'`` and paired with ``q`` gives two residuals:

    geometric    r_G = n . (p' - q)
    photometric  r_C = C(q) + d . (p' - q) - C(p)

whose Jacobian rows in a world twist are ``[p' x n, n]`` and ``[p' x d, d]``. The two are weighed
``lambda`` and ``1 - lambda`` after each is divided by its own robust sigma (1.4826 MAD), so the
balance does not depend on the file's length unit (Open3D's does: metres and millimetres weigh
colour a million times apart); each has its own robust kernel. Intensity is the mean of R, G, B.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.icp.core import Pairs, kernel_weights, plane_rows, robust_scale, solve_twist
from scanqc.registration.transforms import Transform, exp_se3

LAMBDA_GEOMETRIC = 0.5  # with both terms in units of their own noise: equal trust


def colored_residuals(pairs: Pairs, d: NDArray, gray_q: NDArray, gray_p: NDArray) -> tuple[NDArray, NDArray]:
    """(r_G, r_C) of matched pairs; ``d`` and ``gray_q`` at the target points, ``gray_p`` at the sources."""
    e = pairs.p - pairs.q
    return np.einsum("ij,ij->i", e, pairs.n), gray_q + np.einsum("ij,ij->i", e, d) - gray_p


def colored_step(
    pairs: Pairs,
    d: NDArray,
    gray_q: NDArray,
    gray_p: NDArray,
    *,
    kernel: str,
    gate: float,
    lam: float = LAMBDA_GEOMETRIC,
) -> Transform:
    """One robust Gauss-Newton step of the joint objective."""
    rg, rc = colored_residuals(pairs, d, gray_q, gray_p)
    sg = max(1.4826 * float(np.median(np.abs(rg))), 1e-12 * gate)
    sc = max(1.4826 * float(np.median(np.abs(rc))), 1e-9)
    wg = lam * kernel_weights(rg, kernel, robust_scale(rg, kernel, gate)) / sg**2
    wc = (1 - lam) * kernel_weights(rc, kernel, 4.685 * sc if kernel == "tukey" else 1.345 * sc) / sc**2
    Ag, Ac = plane_rows(pairs.p, pairs.n), plane_rows(pairs.p, d)
    H = (Ag * wg[:, None]).T @ Ag + (Ac * wc[:, None]).T @ Ac
    b = (Ag * wg[:, None]).T @ rg + (Ac * wc[:, None]).T @ rc
    return exp_se3(solve_twist(H, b))
