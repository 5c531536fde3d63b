"""Our RANSAC on FPFH matches (registration.ransac): known answers on the real bunny, its checks, its matching."""

import numpy as np
import pytest

from registration import AlignConfig, prepare
from registration.pipeline import choose_voxel
from registration.ransac import MIN_MUTUAL, mutual_matches, ransac
from registration.transforms import apply, make_transform, pose_error, random_rotation, translation

from .conftest import assert_pose_close


def _pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_transform(random_rotation(rng), rng.uniform(-0.05, 0.05, 3))


def test_exact_matches_among_nine_times_as_many_wrong_ones_give_the_pose_exactly(bunny):
    P = bunny("bun045").points[::20]
    T = _pose(1)
    Q = apply(T, P)
    rng = np.random.default_rng(2)
    good = rng.choice(len(P), 40, replace=False)
    wrong = np.stack([rng.integers(0, len(P), 360), rng.integers(0, len(P), 360)], axis=1)
    matches = np.vstack([np.stack([good, good], axis=1), wrong])
    r = ransac(P, Q, matches, distance=1e-4, seed=0, max_iterations=200_000, confidence=0.999)
    assert_pose_close(r.T_target_source, T, rot_tol_deg=1e-4, trans_tol=1e-9)  # arccos resolves ~1e-6 deg
    assert r.inlier_matches >= 40 and r.matches == 400
    assert r.fitness == pytest.approx(1.0)  # every source point lies on the target under the true pose
    assert r.inlier_rmse < 1e-9


def test_the_same_seed_gives_the_same_pose_and_stops_when_confident(bunny):
    P = bunny("bun045").points[::20]
    T = _pose(3)
    Q = apply(T, P)
    matches = np.stack([np.arange(len(P))] * 2, axis=1)
    a = ransac(P, Q, matches, distance=1e-4, seed=5, max_iterations=25_000, confidence=0.95)
    b = ransac(P, Q, matches, distance=1e-4, seed=5, max_iterations=25_000, confidence=0.95)
    assert np.array_equal(a.T_target_source, b.T_target_source)
    assert a.iterations < 25_000  # every match is right: one batch is enough


def test_a_mirror_image_gets_no_pose_that_explains_it(bunny):
    """A reflection keeps every length, and any three points and their mirror images are congruent, so draws pass
    both checks; but no rotation carries more than the points near the mirror plane, and RANSAC says so."""
    P = bunny("bun045").points[::40]
    Q = P * np.array([-1.0, 1.0, 1.0])
    matches = np.stack([np.arange(len(P))] * 2, axis=1)
    r = ransac(P, Q, matches, distance=1e-4, seed=0, max_iterations=5000, confidence=0.95)
    assert r.fitness < 0.05 and r.inlier_matches < 0.03 * len(matches)


def test_fewer_than_three_matches_propose_nothing(bunny):
    P = bunny("bun045").points[:100]
    r = ransac(P, P, np.array([[0, 0], [1, 1]]), distance=0.01, seed=0, max_iterations=1000, confidence=0.95)
    assert np.array_equal(r.T_target_source, np.eye(4)) and r.fitness == 0.0 and r.iterations == 0


def test_real_fpfh_matches_give_the_bunny_pose_before_any_icp(bunny, bunny_gt):
    """bun045 onto bun000 from a random pose: the mutual FPFH matches at the automatic voxel, then RANSAC alone,
    lands within a few degrees (the short ICP that follows in the global stage needs no better)."""
    cfg = AlignConfig()
    M = _pose(11)
    src, tgt = prepare(apply(M, bunny("bun045").points), config=cfg), prepare(bunny("bun000").points, config=cfg)
    V = choose_voxel(src, tgt, cfg)
    s, t = src.level(V, denoise=True), tgt.level(V, denoise=True)
    matches = mutual_matches(src.features(V, 5 * V), tgt.features(V, 5 * V))
    r = ransac(s.points, t.points, matches, distance=1.5 * V, seed=0, max_iterations=25_000, confidence=0.95,
               tgt_tree=t.tree)
    truth = translation(-tgt.origin) @ bunny_gt("bun045", "bun000") @ np.linalg.inv(M) @ translation(src.origin)
    rot, trans = pose_error(r.T_target_source, truth)
    assert rot < 5.0 and trans < 2 * V
    assert r.fitness > 0.5 and r.inlier_matches > 20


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
