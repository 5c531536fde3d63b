"""Long triangles split, the surface unchanged: every edge longer than a bound is halved at its
midpoint, in rounds, each triangle replaced by the two, three or four its split edges make (a quad
left by two split edges cut along its shorter diagonal). An edge is split for both triangles that
share it, so a closed mesh stays closed and every triangle keeps its winding."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def unique_edges(F: NDArray, n_vertices: int) -> tuple[NDArray, NDArray]:
    """The undirected edges of (F, 3) faces, (E, 2) with the lower index first, and for each face's
    edge k (corner k to corner k + 1) its row in them, (F, 3)."""
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    key = e[:, 0] * np.int64(n_vertices) + e[:, 1]
    order = np.argsort(key, kind="stable")
    k = key[order]
    new = np.ones(len(k), bool)
    new[1:] = k[1:] != k[:-1]
    row = np.empty(len(k), np.int64)
    row[order] = np.cumsum(new) - 1
    return e[order[new]], row.reshape(-1, 3)


def split_long_edges(V: NDArray, F: NDArray, max_edge: float, max_rounds: int = 64) -> tuple[NDArray, NDArray, NDArray]:
    """(vertices, faces, face_of): the mesh with no edge longer than ``max_edge`` (> 0), and for
    each new face the input face it lies in. Input vertices keep their indices; midpoints follow."""
    if not max_edge > 0:
        raise ValueError("max_edge must be positive")
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    face_of = np.arange(len(F))
    for _ in range(max_rounds):
        edges, row = unique_edges(F, len(V))
        long = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1) > max_edge
        if not long.any():
            break
        mid = np.full(len(edges), -1, np.int64)
        mid[long] = len(V) + np.arange(int(long.sum()))
        V = np.vstack((V, (V[edges[long, 0]] + V[edges[long, 1]]) / 2))
        M = mid[row]  # M[f, k]: the midpoint on face f's edge k, or -1
        F, face_of = _split_faces(V, F, M, face_of)
    return V, F, face_of


def _rotated(F: NDArray, M: NDArray, j: NDArray):
    """Each face's corners and edge midpoints read from corner j: a, b, c and the midpoints of ab, bc, ca."""
    r = np.arange(len(F))
    return (F[r, j], F[r, (j + 1) % 3], F[r, (j + 2) % 3]), (M[r, j], M[r, (j + 1) % 3], M[r, (j + 2) % 3])


def _split_faces(V, F, M, face_of):
    split = M >= 0
    count = split.sum(axis=1)
    out, of = [F[count == 0]], [face_of[count == 0]]
    one = count == 1  # the split edge read as ab: a p c, p b c
    (a, b, c), (p, _, _) = _rotated(F[one], M[one], np.argmax(split[one], axis=1))
    out.append(np.column_stack((a, p, c, p, b, c)).reshape(-1, 3))
    of.append(np.repeat(face_of[one], 2))
    two = count == 2  # the whole edge read as ca: the corner p b q, the quad a p q c cut along its shorter diagonal
    (a, b, c), (p, q, _) = _rotated(F[two], M[two], (np.argmin(split[two], axis=1) + 1) % 3)
    aq = (np.sum((V[a] - V[q]) ** 2, axis=1) <= np.sum((V[p] - V[c]) ** 2, axis=1))[:, None]
    quad = np.where(aq, np.column_stack((a, p, q, a, q, c)), np.column_stack((a, p, c, p, q, c)))
    out.append(np.column_stack((p, b, q, quad)).reshape(-1, 3))
    of.append(np.repeat(face_of[two], 3))
    three = count == 3  # four: the corners and the middle
    (a, b, c), (p, q, s) = _rotated(F[three], M[three], np.zeros(int(three.sum()), np.int64))
    out.append(np.column_stack((a, p, s, p, b, q, s, q, c, p, q, s)).reshape(-1, 3))
    of.append(np.repeat(face_of[three], 4))
    return np.concatenate(out), np.concatenate(of)
