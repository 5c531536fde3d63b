import numpy as np
import pytest

from scanqc.registration import AlignConfig, InputError, ParameterError, prepare
from scanqc.registration.cloud.normals import estimate_normals
from scanqc.registration.cloud.preprocess import (
    auto_voxel,
    guess_units,
    measure_spacing,
    remove_outliers,
    voxel_downsample,
)
from scanqc.registration.config import IcpLevel
from scanqc.registration.pairwise.pipeline import choose_voxel


def test_spacing_of_a_grid_is_its_pitch():
    g = np.stack(np.meshgrid(np.arange(60), np.arange(60), [0.0]), -1).reshape(-1, 3) * 0.25
    assert measure_spacing(g) == pytest.approx(0.25, rel=1e-6)


def test_auto_voxel_is_scale_equivariant(bunny):
    """The same call works in metres and millimetres: the chosen voxel scales with the data."""
    P = bunny("bun000").points
    v_m = auto_voxel(P)
    v_mm = auto_voxel(P * 1000.0)
    assert v_mm == pytest.approx(1000 * v_m, rel=0.02)
    assert 0.002 < v_m < 0.006  # a 0.15 m bunny: a few mm


def test_auto_voxel_ignores_isolated_outliers(bunny, rng):
    P = bunny("bun000").points
    noisy = np.vstack([P, rng.uniform(P.min(0), P.max(0), size=(len(P) // 20, 3))])
    assert auto_voxel(noisy) == pytest.approx(auto_voxel(P), rel=0.25)


def test_outlier_filter_removes_strays_keeps_surface(bunny, rng):
    P, _ = voxel_downsample(bunny("bun000").points, 0.003)
    strays = rng.uniform(P.min(0), P.max(0), size=(200, 3))
    keep = remove_outliers(np.vstack([P, strays]), radius=0.006)
    kept_surface = np.sum(keep < len(P)) / len(P)
    kept_strays = np.sum(keep >= len(P)) / len(strays)
    assert kept_surface > 0.95 and kept_strays < 0.1


def test_normals_are_unit_and_oriented_outwards(rng):
    d = rng.normal(size=(3000, 3))
    S = d / np.linalg.norm(d, axis=1, keepdims=True)  # unit sphere
    N = estimate_normals(S, 0.3)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-9)
    assert np.mean(np.einsum("ij,ij->i", N, S)) > 0.95
    N2 = estimate_normals(S, None)  # k-NN neighbourhoods
    assert np.mean(np.einsum("ij,ij->i", N2, S)) > 0.95


def test_units_guess():
    assert guess_units(np.array([[0, 0, 0], [0.15, 0.15, 0.1]]))["likely"] == "m"
    assert guess_units(np.array([[0, 0, 0], [300.0, 200.0, 50.0]]))["likely"] == "mm"


def test_far_from_origin_is_shifted_locally(bunny):
    P = bunny("bun000").points + np.array([4.5e5, 5.2e6, 300.0])  # UTM-like coordinates
    prep = prepare(P)
    assert np.abs(prep.points).max() < 1.0
    np.testing.assert_allclose(prep.points + prep.origin, P, atol=1e-9)


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.full((100, 3), np.nan), np.zeros((10, 3)), np.ones((500, 3))])
def test_prepare_rejects_unusable_clouds(bad):
    with pytest.raises(InputError):
        prepare(bad, name="bad.xyz")


def test_prepare_rejects_wrong_shape():
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        prepare(np.zeros((100, 2)))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"voxel_size": -1.0},
        {"voxel_size": float("nan")},
        {"voxel_size": 0.0},
        {"method": "go-icp"},
        {"global_method": "teaser"},
        {"kernel": "cauchy"},
        {"trim": 0.01},
        {"trim": 1.5},
        {"hypotheses": 0},
        {"target_points": 10},
        {"min_fitness": 2.0},
    ],
)
def test_absurd_parameters_are_refused(kwargs):
    with pytest.raises(ParameterError):
        AlignConfig(**kwargs)


def test_explicit_voxel_wins(bunny):
    s, t = prepare(bunny("bun045").points), prepare(bunny("bun000").points)
    assert choose_voxel(s, t, AlignConfig(voxel_size=0.004)) == 0.004


@pytest.mark.parametrize("k", [1, 3, 30])
def test_the_tree_answers_as_scipys_kd_tree_does(rng, k):
    """scanqc.registration.cloud.neighbors.Tree (small_gicp's KD-tree, far queries sorted out by its grid) against
    scipy's
    cKDTree, the reference: the same
    distances and neighbours, inf and index N beyond the bound and past the last point, the same shapes;
    other cKDTree methods still answer."""
    from scipy.spatial import cKDTree

    from scanqc.registration.cloud.neighbors import Tree

    P = rng.random((2000, 3))
    Q = np.vstack([P[:300] + rng.normal(0, 0.01, (300, 3)), rng.random((200, 3)) + 3.0])  # the last 200 far away
    ours, ref = Tree(P), cKDTree(P)
    for bound in (np.inf, 0.02, 0.3, 1e6, 0.0):  # none, tight, loose, beyond the cloud, nothing within
        d, i = ours.query(Q, k=k, distance_upper_bound=bound)
        d_ref, i_ref = ref.query(Q, k=k, distance_upper_bound=bound)
        assert d.shape == d_ref.shape and i.shape == i_ref.shape
        np.testing.assert_allclose(d, d_ref, rtol=1e-12, atol=1e-15)
        assert np.array_equal(i, i_ref)
    for bound in (np.inf, 0.5):
        d, i = Tree(P[:2]).query(Q[:5], k=4, distance_upper_bound=bound)  # more neighbours asked than points
        d_ref, i_ref = cKDTree(P[:2]).query(Q[:5], k=4, distance_upper_bound=bound)
        np.testing.assert_allclose(d, d_ref)
        np.testing.assert_array_equal(i, i_ref)
    assert ours.query(np.empty((0, 3)), k=k)[0].shape == ref.query(np.empty((0, 3)), k=k)[0].shape
    assert sorted(ours.query_ball_point(P[0], 0.05)) == sorted(ref.query_ball_point(P[0], 0.05))


@pytest.mark.parametrize("shape", ["blob", "wide_sparse", "plane", "line", "one_point"])
def test_the_tree_s_grid_never_drops_a_query_with_a_point_within_the_bound(rng, shape):
    """The occupancy grid that spares the KD-tree its far searches only ever rules out queries with no point
    within the bound (cells coarsened on a wide, sparse cloud; flat and degenerate clouds; queries off the
    grid, on cell boundaries and at NaN), so bounded queries stay cKDTree's answers, call after call (the
    grid is skipped for a few calls after it rules out almost nothing)."""
    from scipy.spatial import cKDTree

    from scanqc.registration.cloud.neighbors import Occupancy, Tree

    P = {
        "blob": rng.normal(size=(3000, 3)),
        "wide_sparse": rng.uniform(-1e3, 1e3, (4000, 3)),
        "plane": np.c_[rng.random((3000, 2)), np.zeros(3000)],
        "line": np.c_[rng.random(500), np.zeros((500, 2))],
        "one_point": np.zeros((40, 3)),
    }[shape]
    for bound in (1e-3, 0.05, 0.25, 30.0):
        Q = np.vstack(
            [
                P[rng.integers(0, len(P), 600)] + rng.normal(0, bound, (600, 3)),  # about the bound away
                rng.uniform(P.min(0) - 3 * bound, P.max(0) + 3 * bound, (400, 3)),  # over and off the grid
                np.round(P[:100] / bound) * bound,
            ]
        )  # on cell boundaries
        d_ref, _ = cKDTree(P).query(Q, distance_upper_bound=bound)
        assert Occupancy(P, bound).near(Q)[np.isfinite(d_ref)].all()
        tree, ref = Tree(P), cKDTree(P)
        for _ in range(5):  # filtered, then skipped, then filtered again
            d, i = tree.query(Q, distance_upper_bound=bound)
            d_ref, i_ref = ref.query(Q, distance_upper_bound=bound)
            assert np.array_equal(np.isfinite(d), np.isfinite(d_ref))
            np.testing.assert_allclose(d[np.isfinite(d)], d_ref[np.isfinite(d_ref)], rtol=1e-12, atol=1e-15)
            assert np.array_equal(i, i_ref) or shape == "one_point"  # 40 copies of a point: any of them is nearest
    Q = rng.normal(size=(300, 3))
    Q[7] = np.nan
    d, i = Tree(P).query(Q, distance_upper_bound=0.1)
    assert d[7] == np.inf and i[7] == len(P)
    bad = np.vstack([P, [np.nan, 0.0, 0.0]])  # no finite box: no grid, every query searched
    assert Tree(bad).query(Q, distance_upper_bound=0.1)[0].shape == (len(Q),)


def test_random_subset_is_seeded_distinct_and_in_scan_order():
    from scanqc.registration.cloud.preprocess import random_subset

    for n, k in ((6_000_000, 300_000), (1_000_003, 300_000), (300_001, 300_000), (10, 3)):
        idx = random_subset(n, k, seed=3)
        assert len(idx) == k and np.all(np.diff(idx) > 0) and idx[0] >= 0 and idx[-1] < n  # distinct, sorted
        np.testing.assert_array_equal(idx, random_subset(n, k, seed=3))
        assert not np.array_equal(idx, random_subset(n, k, seed=4))
    np.testing.assert_array_equal(random_subset(5, 8), np.arange(5))
    n, k, draws = 1000, 300, 3000
    hits = np.bincount(np.concatenate([random_subset(n, k, seed=s) for s in range(draws)]), minlength=n)
    width = np.diff((np.arange(k + 1) * n) // k)  # runs 3 or 4 wide: chances 1/3 or 1/4
    expected = np.repeat(draws / width, width)
    assert np.all(np.abs(hits - expected) < 5 * np.sqrt(expected))


def test_sorted_unique_is_numpys_unique():
    from scanqc.registration.cloud.preprocess import sorted_unique

    rng = np.random.default_rng(2)
    for a in (
        rng.integers(0, 1000, 5000),
        rng.integers(-5, 5, (40, 3)),
        np.array([], np.int64),
        np.array([7]),
        rng.normal(size=300),
        np.repeat([3.5, -1.0], 4),
    ):
        np.testing.assert_array_equal(sorted_unique(a), np.unique(a))


@pytest.mark.parametrize("size", [1e-9, 1e-300])
def test_grids_far_finer_than_the_extent_neither_wrap_nor_flag(bunny, size):
    """A cell of 1e-9 m on a 0.15 m bunny is 1.5e8 cells along an axis (more than an int64 key holds for three);
    of 1e-300 the extent over the cell is not even a float. The strays' search calls no point isolated (it
    cannot tell), and the voxel count is each distinct point its own voxel, as it is at any cell far finer
    than the spacing. Before, at 1e-300 the keys wrapped and the strays' search flagged whatever the wrap made of
    them; at 1e-9 the voxel keys wrapped too (their count came out right only because no two collided)."""
    from scanqc.registration.cloud.preprocess import isolated_points, occupied_voxels

    P = bunny("bun000").points
    assert not isolated_points(P, size).any()
    assert occupied_voxels(P, size) == len(np.unique(P, axis=0))
    _, counts = np.unique(np.floor((P - P.min(0)) / 0.01), axis=0, return_counts=True)
    assert occupied_voxels(P, 0.01) == (counts >= 2).sum() < len(counts)  # the usual path: lone points left out


@pytest.mark.parametrize("given", [{"voxel_size": 1e-300}, {"voxel_size": 0.0001}, {"levels": (IcpLevel(voxel=1e-9),)}])
def test_a_voxel_finer_than_the_spacing_is_refused_by_name(bunny, given):
    """The bunny at 0.5 mm spacing: a voxel of 1e-300 m ran the global search on every point for minutes (no point
    merged, no neighbour in a normal's or a feature's radius); 0.1 mm, or an ICP level of 1e-9, is the same
    mistake in kind (a voxel in other units). Refused at once, naming the voxel, by pairs and by stitching."""
    from scanqc.registration import StitchConfig, align, stitch

    A, B = bunny("bun000").points, bunny("bun045").points
    with pytest.raises(ParameterError, match="voxel"):
        align(B, A, config=AlignConfig(**given))
    with pytest.raises(ParameterError, match="voxel"):
        stitch([A, B], config=StitchConfig(align=AlignConfig(**given)))
    assert choose_voxel(prepare(B), prepare(A), AlignConfig(voxel_size=0.0003)) == 0.0003  # over half: taken
