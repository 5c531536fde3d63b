"""The odometry's compiled voxel map against plain references: the first point a voxel (numpy's unique of the
keys), the capped merge (a Python dict of voxels, first come kept, points beyond the range dropped), the search
with the voxels as cells (SciPy's cKDTree within the bound, any number of rings)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from scanqc.registration.errors import ParameterError
from scanqc.registration.kernels.cells import nearest
from scanqc.registration.kernels.voxels import VoxelMap, first_in_voxel
from scanqc.registration.sequence.odometry import LocalMap


def _reference_firsts(P, voxel):
    k = np.floor(P / voxel).astype(np.int64)
    return np.sort(np.unique(k, axis=0, return_index=True)[1])


def test_the_first_point_a_voxel_is_numpys_in_the_points_order():
    rng = np.random.default_rng(0)
    P = rng.normal(scale=30.0, size=(20_000, 3))
    for voxel in (0.05, 0.8, 7.0):
        assert np.array_equal(first_in_voxel(P, voxel), _reference_firsts(P, voxel))
    assert len(first_in_voxel(np.zeros((0, 3)), 1.0)) == 0


def _reference_map(frames, voxel, cap, max_range):
    cells: dict = {}
    for P, origin in frames:
        cells = {k: [p for p in v if np.sum((p - origin) ** 2) <= max_range**2] for k, v in cells.items()}
        for p in P[np.sum((P - origin) ** 2, axis=1) <= max_range**2]:
            got = cells.setdefault(tuple(np.floor(p / voxel).astype(int)), [])
            if len(got) < cap:
                got.append(p)
    return {k: np.array(v) for k, v in cells.items() if v}


def test_the_voxel_map_keeps_the_first_points_of_each_voxel_within_range():
    rng = np.random.default_rng(1)
    frames = [(rng.normal(loc=[3.0 * k, 0, 0], scale=4.0, size=(3000, 3)), np.array([3.0 * k, 0, 0])) for k in range(6)]
    m = VoxelMap(1.0, 5)
    for P, origin in frames:
        assert m.add(P, origin, 9.0)
    ref = _reference_map(frames, 1.0, 5, 9.0)
    assert len(m.key) == len(ref) and len(m.points) == sum(len(v) for v in ref.values())
    for v in range(len(m.key)):
        run = m.points[m.first[v] : m.first[v] + m.count[v]]
        assert np.array_equal(run, ref[tuple(np.floor(run[0]).astype(int))])  # the same points, in arrival order


def test_the_map_searched_by_its_voxels_finds_the_exact_nearest_within_the_bound():
    rng = np.random.default_rng(2)
    m = VoxelMap(0.5, 20)
    m.add(rng.uniform(-10, 10, size=(30_000, 3)), np.zeros(3), 100.0)
    Q = rng.uniform(-11, 11, size=(5000, 3))
    d_ref, i_ref = cKDTree(m.points).query(Q)
    for bound, rings in ((0.4, 1), (1.3, 3)):
        d2, idx = nearest(m.grid(), Q, rings=rings, bound=bound)
        inside = d_ref <= bound
        assert np.array_equal(idx >= 0, inside)
        assert np.allclose(np.sqrt(d2[inside]), d_ref[inside], rtol=0, atol=1e-12)


def test_points_that_are_not_finite_are_left_out():
    m = VoxelMap(1.0, 5)
    P = np.array([[0.5, 0.5, 0.5], [np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [1.5, 0.5, 0.5]])
    assert m.add(P, np.zeros(3), 10.0)
    assert len(m.points) == 2 and np.isfinite(m.points).all()


def test_a_sequence_beyond_the_keys_range_is_refused_not_wrapped():
    local = LocalMap(1e-3, 20)  # 2^20 voxels of 1 mm: 1 km either way
    with pytest.raises(ParameterError, match="larger voxel"):
        local.add(np.array([[2000.0, 0.0, 0.0]]), np.array([2000.0, 0.0, 0.0]), 10.0)
