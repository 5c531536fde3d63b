"""The global stage's features and matches (registration.features): FPFH as Open3D's legacy call gives it, the mutual
matches as the brute force finds them, and the RANSAC on them landing the real bunny."""

import numpy as np
import pytest

from registration import AlignConfig, prepare
from registration.pipeline import choose_voxel
from registration.features import MIN_MUTUAL, mutual_matches
from registration.global_align import ransac
from registration.transforms import apply, make_transform, pose_error, random_rotation, translation


def _brute_mutual(A, B):
    D = ((A[:, None, :] - B[None, :, :]) ** 2).sum(axis=2)
    j, i = D.argmin(axis=1), D.argmin(axis=0)
    s = np.flatnonzero(i[j] == np.arange(len(A)))
    return np.stack([s, j[s]], axis=1)


def test_mutual_matches_are_the_brute_force_ones(bunny):
    cfg = AlignConfig()
    src, tgt = prepare(bunny("bun045").points, config=cfg), prepare(bunny("bun000").points, config=cfg)
    V = choose_voxel(src, tgt, cfg)
    A, B = src.features(V, 5 * V), tgt.features(V, 5 * V)
    got = mutual_matches(A, B)
    assert len(got) >= MIN_MUTUAL
    assert np.array_equal(got, _brute_mutual(A, B))


def test_ties_go_to_the_lower_index_and_too_few_mutual_fall_back_to_every_source_row():
    A = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 5.0]])  # rows 0 and 1 tie for every target row
    B = np.array([[0.0, 0.1], [5.0, 5.1]])
    got = mutual_matches(A, B)  # 2 mutual (0-0, 2-1): fewer than MIN_MUTUAL, so all three source rows
    assert got.tolist() == [[0, 0], [1, 0], [2, 1]]
    rng = np.random.default_rng(0)
    A = rng.random((300, 33))
    B = np.vstack([A[150:] + 1e-9, A[:150] + 1e-9])  # target row k is source row (k + 150) mod 300
    got = mutual_matches(A, B)
    assert np.array_equal(got[:, 1], (got[:, 0] + 150) % 300) and len(got) == 300
    assert mutual_matches(np.empty((0, 33)), B).shape == (0, 2)


def test_our_fpfh_call_gives_open3d_s_legacy_histograms_exactly(bunny):
    from registration._o3d import cloud, o3d
    from registration.features import fpfh

    cfg = AlignConfig()
    src = prepare(bunny("bun090").points, config=cfg)
    V = choose_voxel(src, src, cfg)
    lv = src.level(V, denoise=True)
    m = o3d()
    legacy = m.pipelines.registration.compute_fpfh_feature(
        cloud(lv.points, lv.normals), m.geometry.KDTreeSearchParamHybrid(radius=5 * V, max_nn=100))
    assert np.array_equal(fpfh(lv.points, lv.normals, 5 * V), np.asarray(legacy.data).T)


def test_open3d_s_ransac_on_our_matches_lands_the_bunny_from_a_random_pose(bunny, bunny_gt):
    """bun045 onto bun000 from a random pose: our mutual matches at the automatic voxel, then one RANSAC run, lands
    within a few degrees before any ICP (the short ICP after it in the global stage needs no better)."""
    cfg = AlignConfig()
    rng = np.random.default_rng(11)
    M = make_transform(random_rotation(rng), rng.uniform(-0.05, 0.05, 3))
    src, tgt = prepare(apply(M, bunny("bun045").points), config=cfg), prepare(bunny("bun000").points, config=cfg)
    V = choose_voxel(src, tgt, cfg)
    s, t = src.level(V, denoise=True), tgt.level(V, denoise=True)
    matches = mutual_matches(src.features(V, 5 * V), tgt.features(V, 5 * V))
    r = ransac(s, t, matches, distance=1.5 * V, seed=0, cfg=cfg)
    truth = translation(-tgt.origin) @ bunny_gt("bun045", "bun000") @ np.linalg.inv(M) @ translation(src.origin)
    rot, trans = pose_error(np.asarray(r.transformation), truth)
    assert rot < 5.0 and trans < 2 * V
    assert r.fitness > 0.5


def test_one_blas_thread_inside_the_block_and_the_count_restored_after():
    from registration import _blas

    kind, how = _blas._controller()
    if kind != "openblas":
        pytest.skip(f"numpy's BLAS here is not an OpenBLAS found in the process ({kind})")
    get, put = how
    before = int(get())
    with _blas.one_thread():
        assert int(get()) == 1
        with _blas.one_thread():  # nested: still one, and the outer block's own restore still right
            assert int(get()) == 1
        assert int(get()) == 1
    assert int(get()) == before
    with pytest.raises(ValueError), _blas.one_thread():
        raise ValueError("an error in the block")
    assert int(get()) == before
