"""scanqc.registration.kernels.eig3: the 3 x 3 symmetric eigen-solvers M3C2's normals use, against LAPACK's
``eigh`` on covariances of every shape a neighbourhood has (a plane, a line, a blob, two equal spreads, a
single point's zero matrix)."""

import numpy as np
import pytest

from scanqc.registration.kernels.eig3 import eigh3, smallest3
from scanqc.registration.kernels.jit import nb


@nb.njit(cache=False)
def _solve(Ms):
    A, V, w = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3)
    jac = np.zeros((Ms.shape[0], 4))
    small = np.zeros((Ms.shape[0], 5))
    for i in range(Ms.shape[0]):
        eigh3(Ms[i], A, V, w)
        jac[i, 0], jac[i, 1], jac[i, 2], jac[i, 3] = w[0], V[0, 0], V[1, 0], V[2, 0]
        small[i, 0], small[i, 1], small[i, 2], small[i, 3], small[i, 4] = smallest3(Ms[i], A, V, w)
    return jac, small


def covariances(shape: str, n: int = 3000) -> np.ndarray:
    rng = np.random.default_rng(7)
    spread = {
        "plane": [1.0, 0.7, 0.01],
        "thin plane": [1.0, 1.0, 1e-5],
        "line": [1.0, 0.01, 0.01],
        "blob": [1.0, 0.9, 0.8],
        "two equal": [1.0, 0.1, 0.1],
    }[shape]
    X = rng.normal(size=(n, 20, 3)) * spread @ np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    X -= X.mean(axis=1, keepdims=True)
    return np.ascontiguousarray(np.einsum("nji,njk->nik", X, X) / 20)


@pytest.mark.parametrize("shape", ["plane", "thin plane", "line", "blob", "two equal"])
def test_the_smallest_eigenpair_is_lapacks(shape):
    M = covariances(shape)
    w, v = np.linalg.eigh(M)
    jac, small = _solve(M)
    scale = w[:, 2]
    for got in (jac, small):
        assert np.all(np.abs(got[:, 0] - w[:, 0]) <= 1e-14 * scale)
        vec = got[:, 1:4]
        assert np.allclose(np.linalg.norm(vec, axis=1), 1.0, rtol=0, atol=1e-14)
        # an eigenvector of the smallest eigenvalue: its residual at the rounding level of the matrix
        res = np.einsum("nij,nj->ni", M, vec) - got[:, :1] * vec
        assert np.all(np.linalg.norm(res, axis=1) <= 1e-14 * scale)
        gap = (w[:, 1] - w[:, 0]) / scale
        clear = gap > 1e-3  # where the vector is well defined, it is LAPACK's (up to sign)
        dots = np.abs(np.einsum("ij,ij->i", vec[clear], v[clear, :, 0]))
        assert np.all(1.0 - dots <= 1e-12)
    assert np.allclose(small[:, 4], np.trace(M, axis1=1, axis2=2), rtol=1e-15, atol=0)


def test_degenerate_matrices_get_an_eigenpair_not_nan():
    M = np.ascontiguousarray(
        [
            np.zeros((3, 3)),  # a single point's covariance
            np.eye(3),  # every direction the same
            np.diag([2.0, 2.0, 1.0]),  # two equal, the smallest simple
            np.diag([2.0, 1.0, 1.0]),  # the two smallest equal
            np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]),  # rank one
        ]
    )
    jac, small = _solve(M)
    for got in (jac, small):
        assert np.all(np.isfinite(got))
        vec = got[:, 1:4]
        assert np.allclose(np.linalg.norm(vec, axis=1), 1.0, atol=1e-14)
        res = np.einsum("nij,nj->ni", M, vec) - got[:, :1] * vec
        assert np.all(np.linalg.norm(res, axis=1) <= 1e-13)
    assert np.allclose(small[:, 0], [0.0, 1.0, 1.0, 1.0, 0.0], atol=1e-14)
    assert abs(small[2, 3]) == pytest.approx(1.0)  # diag(2, 2, 1): the z axis
