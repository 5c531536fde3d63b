"""RANSAC on feature matches without Open3D (scanqc.registration.pairwise.ransac): Open3D's matches, its algorithm's
answers on
real scans, an upper bound that never changes the answer, and the edge cases."""

import numpy as np
import pytest

from scanqc.registration import AlignConfig, prepare
from scanqc.registration.kernels.o3d import cloud, o3d
from scanqc.registration.pairwise.pipeline import choose_voxel
from scanqc.registration.pairwise.ransac import Reach, kabsch, mutual_matches, ransac
from scanqc.registration.transforms import make_transform, pose_error, random_rotation


def _o3d_feature(F):
    f = o3d().pipelines.registration.Feature()
    f.data = np.ascontiguousarray(F.T)
    return f


@pytest.fixture(scope="module")
def pair(bunny, bunny_gt):
    """bun045 -> bun000 at the global stage's voxel: levels, FPFH and the true pose."""
    cfg = AlignConfig()
    s, t = prepare(bunny("bun045").points, config=cfg), prepare(bunny("bun000").points, config=cfg)
    V = choose_voxel(s, t, cfg)
    r = cfg.fpfh_radius_factor * V
    T_true = translation(-t.origin) @ bunny_gt("bun045", "bun000") @ translation(s.origin)
    return s.level(V, denoise=True), t.level(V, denoise=True), s.features(V, r), t.features(V, r), V, T_true


def translation(x):
    return make_transform(None, np.asarray(x, dtype=float))


def test_mutual_matches_are_open3d_s(pair):
    _, _, Fs, Ft, _, _ = pair
    ours = mutual_matches(Fs, Ft)
    theirs = np.asarray(
        o3d().pipelines.registration.correspondences_from_features(_o3d_feature(Fs), _o3d_feature(Ft), True, 0.1)
    )
    assert np.array_equal(ours, theirs)
    one_way = np.asarray(
        o3d().pipelines.registration.correspondences_from_features(_o3d_feature(Fs), _o3d_feature(Ft), False)
    )
    assert np.array_equal(mutual_matches(Fs, Ft, min_ratio=1.01), one_way)  # too few mutual: every source's nearest


def test_matches_settle_near_ties_exactly():
    """Rows equal to rounding in float32 are told apart on their float64 distances, lowest index on a tie."""
    base = np.random.default_rng(0).uniform(0, 100, (50, 33))
    near = base[7] + 1e-9
    B = np.vstack([base, near[None], base[7][None]])  # rows 50 and 51: 1e-9 away from row 7, and row 7 itself
    M = mutual_matches(base[7:8], B, min_ratio=0.0)
    assert M.tolist() == [[0, 7]]  # 7 and 51 tie exactly: the lower index; 50 is 1e-9 farther
    assert mutual_matches(near[None], B, min_ratio=0.0).tolist() == [[0, 50]]


def test_ransac_finds_the_bunny_pose_for_every_seed(pair):
    S, T, Fs, Ft, V, T_true = pair
    M = mutual_matches(Fs, Ft)
    for seed in range(4):
        r = ransac(S.points, T.points, M, 1.5 * V, seed=seed, max_draws=25_000, confidence=0.95, tree=T.tree)
        rot, trans = pose_error(r.transformation, T_true)
        assert rot < 5 and trans < 5 * V, (seed, rot, trans)
        assert r.fitness > 0.6 and r.inliers == round(r.fitness * len(S)) and 0 < r.inlier_rmse < 1.5 * V
        assert 0 < r.judged <= r.draws <= 25_000


def test_its_answers_are_distributed_as_open3d_s(pair):
    """Over seeds, the best shares of inliers both searches reach are alike (each seed is a different draw)."""
    S, T, Fs, Ft, V, _ = pair
    M = mutual_matches(Fs, Ft)
    m = o3d()
    R = m.pipelines.registration
    ours, theirs = [], []
    for seed in range(6):
        ours.append(ransac(S.points, T.points, M, 1.5 * V, seed=seed, max_draws=25_000, confidence=0.95).fitness)
        m.utility.random.seed(seed)
        theirs.append(
            R.registration_ransac_based_on_correspondence(
                cloud(S.points),
                cloud(T.points),
                m.utility.Vector2iVector(M),
                1.5 * V,
                R.TransformationEstimationPointToPoint(False),
                3,
                [R.CorrespondenceCheckerBasedOnEdgeLength(0.9), R.CorrespondenceCheckerBasedOnDistance(1.5 * V)],
                R.RANSACConvergenceCriteria(25_000, 0.95),
            ).fitness
        )
    assert abs(np.mean(ours) - np.mean(theirs)) < 0.05 and min(ours) > 0.6 and min(theirs) > 0.6


class _NoBound:
    def inside(self, S, R, t):
        return np.ones((len(R), len(S)), dtype=bool)


def test_the_reach_bound_never_changes_the_answer(pair):
    S, T, Fs, Ft, V, _ = pair
    M = mutual_matches(Fs, Ft)
    for seed in range(3):
        a = ransac(S.points, T.points, M, 1.5 * V, seed=seed, max_draws=25_000, confidence=0.95)
        b = ransac(S.points, T.points, M, 1.5 * V, seed=seed, max_draws=25_000, confidence=0.95, reach=_NoBound())
        assert np.array_equal(a.transformation, b.transformation) and a.fitness == b.fitness and a.draws == b.draws
        assert a.judged <= b.judged


def test_reach_marks_every_cell_within_the_distance():
    rng = np.random.default_rng(3)
    T = rng.uniform(-1, 1, (400, 3)) * [1, 1, 0.05]
    d = 0.07
    reach = Reach(T, d)
    X = rng.uniform(-1.3, 1.3, (20000, 3)) * [1, 1, 0.2]
    near = np.min(((X[:, None, :] - T[None]) ** 2).sum(axis=2), axis=1) <= d * d
    inside = reach.inside(X, np.eye(3)[None], np.zeros((1, 3)))[0]
    assert inside[near].all()  # a bound: nothing within the distance is left out
    assert inside.mean() < 4 * near.mean()  # and not a loose one (within about two distances)


def test_kabsch_recovers_a_rigid_motion_and_never_reflects():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(5, 4, 3))
    Rt = np.stack([random_rotation(rng) for _ in range(5)])
    t = rng.normal(size=(5, 3))
    B = np.einsum("nij,nkj->nki", Rt, A) + t[:, None]
    R, tt = kabsch(A, B)
    assert np.allclose(R, Rt, atol=1e-10) and np.allclose(tt, t, atol=1e-10)
    R2, _ = kabsch(A[:1], A[:1] * [1, 1, -1])  # a mirror image: the best rotation, not the mirror
    assert np.isclose(np.linalg.det(R2[0]), 1.0)


def test_too_few_matches_or_no_distance_give_no_pose(pair):
    S, T, _, _, V, _ = pair
    for M, d in ((np.zeros((2, 2), int), V), (np.array([[0, 0], [1, 1], [2, 2]]), 0.0)):
        r = ransac(S.points, T.points, M, d, seed=0)
        assert r.fitness == 0 and np.array_equal(r.transformation, np.eye(4)) and r.draws == 0
