"""The compiled nearest-other-point sweep (scanqc.registration.kernels.spacing) against SciPy's KD-tree, and the scan
spacing it gives against the KD-tree path of measure_spacing: value for value."""

import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from scanqc.registration.cloud.preprocess import measure_spacing
from scanqc.registration.kernels.spacing import nearest_other_distances


def _clouds(bunny, rng):
    P = bunny("bun000").points
    plane = rng.random((60_000, 3)) * [1.0, 1.0, 0.0]
    return {
        "bunny": P,
        "plane with far strays": np.vstack([plane, rng.random((25, 3)) * 1000.0]),
        "line": np.c_[np.linspace(0, 1, 30_000), np.zeros(30_000), np.zeros(30_000)] + rng.normal(0, 1e-7, (30_000, 3)),
        "volume": rng.random((50_000, 3)),
        "duplicates": np.repeat(rng.random((3000, 3)), 3, axis=0),
        "two far clusters": np.vstack([rng.random((20_000, 3)) * 0.01, rng.random((20_000, 3)) * 0.01 + 100.0]),
        "large coordinates": P + np.array([5.0e6, 4.0e6, 300.0]),
    }


def test_nearest_other_distances_equal_the_kd_tree(bunny, rng):
    for name, P in _clouds(bunny, rng).items():
        q = rng.choice(len(P), 2000, replace=False)
        want = cKDTree(P).query(P[q], k=2)[0][:, 1]
        got = nearest_other_distances(P, q)
        assert np.array_equal(got, want), name


def test_the_grid_search_gives_the_kd_tree_distances(bunny, rng):
    """On M3C2's grid (octants or not): value for value, with cells of a few, tens and thousands of points (a
    stray beyond two rings of cells and cells too full for a search take the sweep)."""
    from scanqc.registration.kernels.cells import CellGrid
    from scanqc.registration.kernels.spacing import grid_nearest_other_distances

    for name, P in _clouds(bunny, rng).items():
        q = rng.choice(len(P), 2000, replace=False)
        want = cKDTree(P).query(P[q], k=2)[0][:, 1]
        ext = float(np.ptp(P, axis=0).max())
        for cell in (ext / 2000, ext / 100, ext / 3):
            try:
                grid = CellGrid(P, cell, octants=cell > ext / 200)
            except ValueError:  # (too many cells for the extent: M3C2 refuses that scale)
                continue
            assert np.array_equal(grid_nearest_other_distances(grid, P, q), want), (name, cell)


def test_measure_spacing_on_a_grid_is_the_swept_value(bunny):
    from scanqc.registration.kernels.cells import CellGrid

    P = bunny("bun000").points
    for sample in (1000, 4000):
        assert measure_spacing(P, sample=sample, grid=CellGrid(P, 0.0064)) == measure_spacing(P, sample=sample)


def test_a_duplicate_is_at_distance_zero_and_strays_far():
    P = np.array([[0.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0], [10.0, 5.0, 0]])
    got = nearest_other_distances(P, np.array([0, 1, 2, 3]))
    assert got.tolist() == [0.0, 0.0, 1.0, pytest.approx(np.hypot(9.0, 5.0))]


def test_bad_input_is_refused():
    from scanqc.registration.kernels.cells import CellGrid
    from scanqc.registration.kernels.spacing import grid_nearest_other_distances

    P = np.random.default_rng(0).random((100, 3))
    with pytest.raises(ValueError, match="not over these points"):
        grid_nearest_other_distances(CellGrid(P, 0.2), P[:-1], np.array([0]))
    with pytest.raises(ValueError):
        nearest_other_distances(np.zeros((1, 3)), np.array([0]))
    with pytest.raises(ValueError):
        nearest_other_distances(np.array([[0.0, 0, 0], [np.nan, 0, 0]]), np.array([0]))


def test_measure_spacing_is_the_same_by_either_path(bunny, rng, monkeypatch):
    """With the kernels loaded (an inspection) the sweep answers, otherwise the KD-tree: the same value,
    including beyond the 300,000 points where the tree is built on a subset."""
    import scanqc.registration.kernels.jit  # noqa: F401  (the sweep's condition)

    big = np.vstack([bunny("bun000").points + rng.normal(0, 1e-4, (40256, 3)) for _ in range(9)])
    clouds = {k: P for k, P in _clouds(bunny, rng).items() if k != "duplicates"}  # all at 0: refused either way
    clouds["360,000 points"] = big
    swept = {k: measure_spacing(P) for k, P in clouds.items()}
    monkeypatch.delitem(sys.modules, "scanqc.registration.kernels.jit")
    for k, P in clouds.items():
        assert measure_spacing(P) == swept[k], k


def test_k_nearest_are_the_brute_force_ones():
    """The sweep's k nearest points (the point itself first) have the brute force's distances, on a scan and on
    a regular grid (ties everywhere: the sets may differ there, never the distances)."""
    from scanqc.registration.kernels.spacing import k_nearest

    grid = np.stack(np.meshgrid(*(np.arange(12.0),) * 3), -1).reshape(-1, 3)
    scan = np.random.default_rng(3).normal(size=(3000, 3)) * [30.0, 10.0, 0.2]
    for P in (scan, grid):
        q = np.random.default_rng(0).choice(len(P), 200, replace=False)
        d, i = k_nearest(P, q, 12)
        full = np.sort(np.linalg.norm(P[q][:, None] - P[None], axis=2), axis=1)[:, :12]
        np.testing.assert_allclose(d, full, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(P[i] - P[q][:, None], axis=2), d, rtol=0, atol=1e-12)
        assert np.array_equal(i[:, 0], q)  # (no duplicates here: each point is its own nearest)
