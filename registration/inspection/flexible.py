"""Flexible parts (``inspect --flexible``): the nominal deformed toward the scan by a smooth field.

A part inspected in its free state (sheet metal, plastic panels) bends under its own weight or
springs back; "virtual clamping" takes the bending out of the deviations while local defects stay.
After the rigid best fit, the nominal is moved by a deformation graph (Sumner et al. 2007's
embedded deformation, with translations at the nodes): nodes every half stiffness length over
the scanned surface, each scan point moved by its four nearest nodes' translations blended with
Sumner's weights. The node translations minimise, by iteratively reweighted least squares,

    sum_i rho(d_i - n_i . u(x_i))  +  lambda sum_a |u_a - mean of u over a's neighbours|^2

where ``d_i`` is the point's signed deviation along the nominal normal ``n_i`` (the linearised,
small-deformation form of non-rigid point-to-plane ICP, Amberg et al. 2007), ``rho`` Tukey's kernel
(a dent's points stop pulling the field once it stands out of
the residuals' own noise, the scanner's, measured as the bend comes out: not the rigid fit's RMS, which holds
the bend) and the second
term the graph's bending (each node against its neighbours' mean: a tilt costs nothing, a curvature does). The
stiffness length (default a tenth of the part's
diagonal) sets how wide a bend the field follows: undulations much narrower than it stay in the map.
The deviations reported are then the points' offsets from the deformed nominal, and the field's
normal component at every point is the deformation layer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError


@dataclass(frozen=True)
class Flexible:
    """What the deformation did: the per-point normal component of the field (``deformation``) and
    its summary."""

    deformation: NDArray[np.float64]
    stiffness_length: float
    nodes: int
    max_abs: float
    rms: float

    def to_dict(self) -> dict:
        return {"stiffness_length": self.stiffness_length, "nodes": self.nodes, "max": self.max_abs, "rms": self.rms}


def _nodes(X: NDArray, spacing: float) -> NDArray[np.float64]:
    """The graph's nodes: the mean of the points in each ``spacing`` cell. A spacing so fine that the cells
    pass int64, or that a node has fewer than four points to hold it, is no smooth field: refused."""
    rows = np.floor((X - X.min(0)) / spacing)
    if not (np.all(np.isfinite(rows)) and float(rows.max(initial=0.0)) < 2.0**62):
        raise ParameterError(f"the stiffness length {2 * spacing!r} is too short for the part's extent")
    _, inv = np.unique(rows.astype(np.int64), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    if 4 * (int(inv.max(initial=-1)) + 1) > len(X):
        raise ParameterError(
            f"the stiffness length {2 * spacing!r} is too short for this scan: "
            f"{int(inv.max()) + 1} nodes for {len(X)} points (at least 4 points a node)"
        )
    n = np.bincount(inv).astype(np.float64)
    return np.stack([np.bincount(inv, X[:, k]) for k in range(3)], axis=1) / n[:, None]


def _blend(X: NDArray, nodes: NDArray, k: int = 4):
    """Sumner's weights: (1 - d / d_max)^2 over the k nearest nodes, d_max the (k + 1)-th distance."""
    from scipy.spatial import cKDTree

    kk = min(k + 1, len(nodes))
    d, j = cKDTree(nodes).query(X, k=kk)
    d, j = d.reshape(len(X), kk), j.reshape(len(X), kk)
    dmax = d[:, -1:] if kk > 1 else d[:, :1] + 1.0
    w = np.clip(1.0 - d[:, : max(kk - 1, 1)] / np.maximum(dmax, 1e-300), 0.0, None) ** 2
    w /= np.maximum(w.sum(1, keepdims=True), 1e-300)
    return w, j[:, : max(kk - 1, 1)]


def _skew_rows(d: NDArray) -> NDArray:
    """(E, 3, 3) matrices [d]x, so that [d]x w = d x w."""
    S = np.zeros((len(d), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -d[:, 2], d[:, 1], -d[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = d[:, 2], -d[:, 1], d[:, 0]
    return S


def _rigidity(nodes: NDArray, k: int = 6):
    """Embedded deformation's regulariser, linearised: for each node a and neighbour b,
    ``t_a + w_a x (g_b - g_a) - t_b`` (3 rows): neighbours that move as one rigid piece cost
    nothing, so a smooth bend is cheap and a kink is not. Unknowns per node: t (3), w (3)."""
    from scipy import sparse
    from scipy.spatial import cKDTree

    kk = min(k + 1, len(nodes))
    _, j = cKDTree(nodes).query(nodes, k=kk)
    j = j.reshape(len(nodes), kk)
    a, b = np.repeat(np.arange(len(nodes)), kk - 1), j[:, 1:].ravel()
    E = len(a)
    rows = (3 * np.arange(E)[:, None] + np.arange(3)).ravel()  # (E*3)
    eye = np.arange(3)
    r_t = np.repeat(rows, 2)
    c_t = np.column_stack([(6 * a[:, None] + eye).ravel(), (6 * b[:, None] + eye).ravel()]).ravel()
    v_t = np.tile([1.0, -1.0], 3 * E)
    W = -_skew_rows(nodes[b] - nodes[a])  # w x d = -[d]x w
    r_w = np.repeat(rows, 3)
    c_w = (6 * a[:, None, None] + 3 + eye[None, None, :] + 0 * eye[None, :, None]).ravel()
    return sparse.csr_matrix((np.r_[v_t, W.ravel()], (np.r_[r_t, r_w], np.r_[c_t, c_w])), shape=(3 * E, 6 * len(nodes)))


def deform(
    X: NDArray,
    dev: NDArray,
    normals: NDArray,
    *,
    stiffness: float,
    noise: float,
    iterations: int = 16,
    bending: float = 0.1,
) -> tuple[NDArray, Flexible]:
    """Deviations of the points ``X`` (signed ``dev`` along the nominal ``normals``) from the nominal
    deformed by the smooth field, and the field."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    if not (np.isfinite(stiffness) and stiffness > 0):
        raise ParameterError(f"the stiffness length must be a positive length, got {stiffness!r}")
    nodes = _nodes(X, stiffness / 2.0)
    w, j = _blend(X, nodes)
    n, k = w.shape
    # the normal component of sum_j w_j (t_j + w_j x (x - g_j)): n.t_j and ((x - g_j) x n).w_j
    lever = np.cross(X[:, None, :] - nodes[j], normals[:, None, :])  # (n, k, 3)
    coef = np.concatenate([w[:, :, None] * normals[:, None, :], w[:, :, None] * lever], axis=2)  # (n, k, 6)
    rows = np.repeat(np.arange(n), 6 * k)
    cols = (6 * j[:, :, None] + np.arange(6)).reshape(n, -1).ravel()
    A = sparse.csr_matrix((coef.reshape(n, -1).ravel(), (rows, cols)), shape=(n, 6 * len(nodes)))
    D = _rigidity(nodes)
    per_node = n / len(nodes)
    lam = bending * per_node  # the regulariser weighs like one node's worth of points
    r, rw = dev.copy(), np.ones(n)
    u = np.zeros(6 * len(nodes))
    start = 4.685 * 1.4826 * float(np.median(np.abs(dev))) + 4.685 * noise
    for it in range(iterations):  # graduated: the kernel narrows from the whole bend to the scanner's noise
        # the floor is the residuals' own robust spread once the bend is out (the scanner's noise), not the rigid
        # fit's RMS: that holds the bend, and a kernel that wide never lets go of a dent shallower than the bend
        spread = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        scale = max(4.685 * spread, start * 0.5**it, 1e-12)
        rw = np.clip(1 - (r / scale) ** 2, 0, None) ** 2
        Aw = A.multiply(rw[:, None]).tocsr()
        H = (A.T @ Aw + lam * (D.T @ D) + 1e-9 * per_node * sparse.identity(A.shape[1])).tocsc()
        u_new = spsolve(H, Aw.T @ dev)
        r = dev - A @ u_new
        u = u_new
    field = A @ u
    return dev - field, Flexible(
        field, float(stiffness), len(nodes), float(np.max(np.abs(field))), float(np.sqrt(np.mean(field**2)))
    )


def flexible_field(X: NDArray, field, cad, *, stiffness: float | None, noise: float):
    """The deviation field of a rigidly fitted scan ``X`` (CAD frame) with the bending taken out,
    and what was taken out (:class:`Flexible`). ``stiffness`` None: a tenth of the CAD's diagonal."""
    from dataclasses import replace

    V, F = cad.vertices, cad.faces
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fn = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-300)
    if float(np.einsum("ij,ij->", V[F[:, 0]], c)) < 0:  # negative volume: wound inwards, and signed so
        fn = -fn
    L = stiffness if stiffness is not None else 0.1 * float(np.linalg.norm(np.ptp(V, axis=0)))
    dev, flex = deform(X, field.signed, fn[field.face], stiffness=L, noise=max(noise, 1e-12))
    return replace(field, signed=dev), flex
