"""Pairwise registration on the real bunny samples, with ground truth from bun.conf."""

import numpy as np
import pytest

from scanqc.registration import AlignConfig, align, align_prepared, load, prepare
from scanqc.registration.transforms import apply, invert, make_transform, random_rotation

from .conftest import BUNNY, BUNNY_ROT_DEG, BUNNY_TRANS, assert_pose_close


def _moved(rng, P):
    c = P.mean(0)
    M = (
        make_transform(None, c)
        @ make_transform(random_rotation(rng), rng.uniform(-0.1, 0.1, 3))
        @ make_transform(None, -c)
    )
    return apply(M, P), M


@pytest.mark.parametrize("trial", range(3))
def test_bun045_from_random_pose(bunny, bunny_gt, rng, trial):
    for _ in range(trial):
        rng.random()
    P, M = _moved(np.random.default_rng(100 + trial), bunny("bun045").points)
    r = align(P, bunny("bun000"))
    assert r.status == "ok", r.reason
    assert_pose_close(
        r.T_target_source, bunny_gt("bun045", "bun000") @ invert(M), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS
    )
    # diagnostics carried by the result
    assert 0.8 < r.fitness <= 1.0 and 0 < r.inlier_rmse < 0.001
    assert len(r.icp_levels) >= 2 and all(lv.iterations >= 1 for lv in r.icp_levels)
    assert set(r.timings) >= {"preprocess_s", "global_s", "icp_s", "total_s"}
    assert r.global_stage is not None and len(r.global_stage.hypotheses) >= 2


@pytest.mark.parametrize("name", ["bun090", "bun270"])
def test_low_overlap_pairs(bunny, bunny_gt, name):
    P, M = _moved(np.random.default_rng(7), bunny(name).points)
    r = align(P, bunny("bun000"))
    assert r.status == "ok", r.reason
    assert_pose_close(
        r.T_target_source, bunny_gt(name, "bun000") @ invert(M), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS
    )
    assert r.fitness < 0.7  # it knows the overlap is partial


def test_noisy_sparse_variant(bunny, bunny_gt):
    rng = np.random.default_rng(3)
    src = bunny("bun045").points
    s = src[rng.random(len(src)) < 0.25]  # 25 % density, 0.3 mm noise, 5 % outliers
    s = s + rng.normal(scale=0.0003, size=s.shape)
    s = np.vstack([s, rng.uniform(s.min(0), s.max(0), size=(len(s) // 20, 3))])
    P, M = _moved(rng, s)
    r = align(P, bunny("bun000"))
    assert r.status == "ok", r.reason
    assert_pose_close(
        r.T_target_source, bunny_gt("bun045", "bun000") @ invert(M), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS
    )


def test_non_overlapping_scans_fail(bunny):
    """bun180 sees the back of the bunny, bun000 the front: no true pose exists."""
    r = align(bunny("bun180"), bunny("bun000"))
    assert r.status == "failed"
    assert r.reason and "surfaces do not coincide" in r.reason or "overlap" in r.reason


def test_uniform_noise_fails(bunny, rng):
    T = bunny("bun000").points
    noise = rng.uniform(T.min(0), T.max(0), size=(20000, 3))
    r = align(noise, T)
    assert r.status == "failed"


def test_same_seed_same_answer_and_seed_is_recorded(bunny):
    """Same inputs and seed: the same pose, bit for bit (the RANSAC's draws are numpy's, seeded, in a fixed order;
    Open3D's, which it replaced, could stop a few iterations apart on a loaded machine)."""
    a = align(bunny("bun045"), bunny("bun000"), seed=5)
    b = align(bunny("bun045"), bunny("bun000"), seed=5)
    assert np.array_equal(a.T_target_source, b.T_target_source)
    assert a.diagnostics["seed"] == 5


def test_known_init_skips_global_stage(bunny, bunny_gt):
    T0 = bunny_gt("bun045", "bun000") @ make_transform(
        random_rotation(np.random.default_rng(1), max_angle_deg=2), [0.002, 0, 0]
    )
    r = align(bunny("bun045"), bunny("bun000"), T_init=T0)
    assert r.global_stage is None and r.diagnostics["global_skipped"]
    assert r.status == "ok"
    assert_pose_close(r.T_target_source, bunny_gt("bun045", "bun000"), rot_tol_deg=0.5, trans_tol=0.0005)


def test_scan_against_mesh_target(bunny, bunny_poses):
    """A scan registered onto the (decimated) zippered reconstruction mesh, as to a CAD model."""
    zipper = load(BUNNY / "reconstruction" / "bun_zipper_res2.ply")
    P, M = _moved(np.random.default_rng(11), bunny("bun045").points)
    r = align(P, zipper)
    assert r.status == "ok", r.reason
    assert_pose_close(
        r.T_target_source, bunny_poses["bun045.ply"] @ invert(M), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS
    )


def test_units_in_millimetres_give_the_same_pose(bunny, bunny_gt):
    s, t = bunny("bun045").points * 1000, bunny("bun000").points * 1000
    r = align(s, t)
    T = bunny_gt("bun045", "bun000").copy()
    T[:3, 3] *= 1000
    assert r.status == "ok"
    assert_pose_close(r.T_target_source, T, rot_tol_deg=BUNNY_ROT_DEG, trans_tol=2.0)
    assert r.diagnostics["source"]["units"]["likely"] == "mm"


def test_far_from_origin_coordinates(bunny, bunny_gt):
    off = np.array([4.5e5, 5.2e6, 250.0])
    src = bunny("bun045").points + off
    r = align(src, bunny("bun000").points + off)
    assert r.status == "ok"
    # judge the motion of the points themselves (a far-away frame amplifies rotation noise in t)
    T_near = make_transform(None, -off) @ r.T_target_source @ make_transform(None, off)
    assert_pose_close(T_near, bunny_gt("bun045", "bun000"), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS)
    moved = apply(r.T_target_source, src) - off
    expected = apply(bunny_gt("bun045", "bun000"), src - off)
    assert np.max(np.linalg.norm(moved - expected, axis=1)) < 0.003


def test_prepared_path_matches_one_shot(bunny):
    s, t = prepare(bunny("bun045")), prepare(bunny("bun000"))
    a = align_prepared(s, t, seed=0)
    b = align(bunny("bun045"), bunny("bun000"), seed=0)
    np.testing.assert_allclose(a.T_target_source, b.T_target_source, atol=1e-6)  # see the test above
    c = align_prepared(s, t, seed=0)  # reuses cached levels and features
    np.testing.assert_allclose(a.T_target_source, c.T_target_source, atol=1e-6)


def test_progress_callback_reaches_the_end(bunny):
    seen = []
    align(bunny("bun045"), bunny("bun000"), on_progress=lambda st, f, m: seen.append((st, f, m)))
    stages = [s for s, _, _ in seen]
    assert stages[0] == "preprocess" and "global" in stages and "icp" in stages and stages[-1] == "done"
    fr = [f for _, f, _ in seen]
    assert fr == sorted(fr) and fr[-1] == 1.0


def test_library_writes_nothing_to_stdout_or_stderr(bunny, capfd):
    align(bunny("bun180"), bunny("bun000"))  # a hard case: Open3D's C++ side would warn
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_trimmed_config_on_real_low_overlap(bunny, bunny_gt):
    r = align(bunny("bun090"), bunny("bun000"), config=AlignConfig(trim=0.5))
    assert r.status == "ok"
    assert_pose_close(r.T_target_source, bunny_gt("bun090", "bun000"), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS)


def test_a_pose_marginal_on_both_counts_is_not_trusted():
    """The figures of a 3DMatch pose 136 deg and 6 m off (Open3D's FGR answer, refined) scraped past each
    limit on its own: fitness 0.181 (need 0.15), plane ratio 0.399 (need under 0.4). Together they fail;
    the true 3DMatch pose (0.448, 0.282) and the weakest true bunny pair (bun270 noisy: 0.393, 0.24) pass."""
    from scanqc.registration.pairwise.verify import Agreement, verify

    def judge(fitness, ratio):
        return verify(
            Agreement(fitness, float("nan"), 0.5, ratio * 0.04, 0.04), min_fitness=0.15, max_plane_rmse_ratio=0.4
        )

    wrong = judge(0.181, 0.399)
    assert not wrong.trusted and "marginal on both counts" in wrong.reason
    assert judge(0.448, 0.282).trusted and judge(0.393, 0.24).trusted
    assert not judge(0.14, 0.1).trusted and not judge(0.9, 0.41).trusted  # each limit still holds alone
