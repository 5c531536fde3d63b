"""A sparse pose graph (Gauss-Newton on SE(3), scipy's sparse solver): the keyframes' poses made consistent with
their odometry edges and loop closures. Open3D's ``global_optimization`` builds its normal equations dense:
330 keyframes took 120 MB and 1,000 took 830 MB (quadratic in the sequence's length); here they take the
edges' few blocks. Loop edges are weighted by a Cauchy kernel (a loop that disagrees with the rest pulls less
and less), and the first pose is held."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.sequence.deskew import _exps, _hat, _logs


def _adjoint(T: NDArray) -> NDArray:
    """(M, 6, 6) adjoints of (M, 4, 4) motions for twists ordered (w, v)."""
    R, t = T[:, :3, :3], T[:, :3, 3]
    A = np.zeros((len(T), 6, 6))
    A[:, :3, :3] = R
    A[:, 3:, 3:] = R
    A[:, 3:, :3] = _hat(t) @ R
    return A


def optimise_graph(
    poses: NDArray, edges: NDArray, measured: NDArray, loop: NDArray, *, info: float = 1e4, scale: float = 1.0
) -> NDArray[np.float64]:
    """Poses (N, 4, 4, T_world_node) that best agree with the measured relative poses (M, 4, 4: node j in node
    i's frame, for the rows (i, j) of ``edges``); ``loop`` marks the edges the Cauchy kernel (of ``scale``, in
    the twist's units) weighs down where they disagree. Node 0 is held where it is."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    X = np.array(poses, np.float64)
    n, (i, j) = len(X), np.asarray(edges, np.int64).T
    Zinv = np.linalg.inv(measured)
    for _ in range(30):
        Tij = np.einsum("nab,nbc->nac", np.linalg.inv(X[i]), X[j])
        e = _logs(np.einsum("nab,nbc->nac", Zinv, Tij))
        w = np.full(len(e), info)
        w[loop] = info / (1.0 + info * np.einsum("ni,ni->n", e[loop], e[loop]) / scale**2)
        Ji, Jj = -_adjoint(np.linalg.inv(Tij)), np.broadcast_to(np.eye(6), (len(e), 6, 6))
        rows, cols, vals, b = [], [], [], np.zeros(6 * n)
        for a, Ja in ((i, Ji), (j, Jj)):
            np.add.at(b, (6 * a[:, None] + np.arange(6)).ravel(), (w[:, None] * np.einsum("nki,nk->ni", Ja, e)).ravel())
            for c, Jc in ((i, Ji), (j, Jj)):
                blk = w[:, None, None] * np.einsum("nki,nkj->nij", Ja, Jc)
                rows.append(np.broadcast_to((6 * a[:, None] + np.arange(6))[:, :, None], blk.shape).ravel())
                cols.append(np.broadcast_to((6 * c[:, None] + np.arange(6))[:, None, :], blk.shape).ravel())
                vals.append(blk.ravel())
        H = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(6 * n, 6 * n))
        H = H.tocsc()[6:, 6:]  # node 0 held
        dx = np.r_[np.zeros(6), spsolve(H, -b[6:])].reshape(n, 6)
        X = np.einsum("nab,nbc->nac", X, _exps(dx))
        if np.abs(dx).max() < 1e-9:
            break
    return X
