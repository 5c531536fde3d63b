"""scanqc.registration.kernels.cluster: points within a radius grouped as SciPy groups them (query_pairs, then
connected_components), group for group and number for number."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from scanqc.registration.kernels.cluster import radius_groups


def scipy_groups(P, r):
    pairs = cKDTree(P).query_pairs(r, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(P), len(P)))
    return connected_components(g, directed=False)


CASES = ["uniform", "clusters", "duplicates", "lattice at the radius", "lattice below it", "far apart"]


@pytest.mark.parametrize("case", CASES)  # (far apart: over 2**21 cubes along x, the cubes sorted as columns)
def test_the_groups_are_scipys(case):
    rng = np.random.default_rng(4)
    P, r = {
        "uniform": (rng.uniform(-5, 5, (8000, 3)), 0.25),
        "clusters": (np.vstack([c + rng.normal(0, 0.05, (300, 3)) for c in rng.uniform(-50, 50, (20, 3))]), 0.1),
        "duplicates": (np.repeat(rng.uniform(0, 1, (50, 3)), 3, axis=0), 1e-9),
        "lattice at the radius": (np.stack(np.meshgrid(*[np.arange(6.0)] * 3), -1).reshape(-1, 3), 1.0),
        "lattice below it": (np.stack(np.meshgrid(*[np.arange(6.0)] * 3), -1).reshape(-1, 3), 0.999),
        "far apart": (np.vstack([rng.normal(0, 0.3, (600, 3)), rng.normal(0, 0.3, (600, 3)) + [1e7, 0, 0]]), 0.1),
    }[case]
    P = P[rng.permutation(len(P))]
    n, labels = radius_groups(P, r)
    n_ref, ref = scipy_groups(P, r)
    assert n == n_ref and np.array_equal(labels, ref)


def test_nothing_and_bad_input():
    assert radius_groups(np.zeros((0, 3)), 1.0)[0] == 0
    for bad in (
        (np.zeros((3, 3)), 0.0),
        (np.array([[0.0, 0, np.nan]]), 1.0),
        (np.array([[0.0, 0, 0], [1e30, 0, 0]]), 1e-30),
    ):
        with pytest.raises(ValueError):
            radius_groups(*bad)
