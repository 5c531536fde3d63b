"""ICP family on known transforms: every method and kernel, trimming, multi-scale, stop reasons."""

import numpy as np
import pytest

from scanqc.registration import AlignConfig, IcpLevel, align
from scanqc.registration.cloud.preprocess import make_level
from scanqc.registration.config import Convergence
from scanqc.registration.icp import kernel_weights, refine_levels
from scanqc.registration.transforms import apply, exp_se3

from .conftest import assert_pose_close, asymmetric_shape

SMALL = exp_se3([0.03, -0.02, 0.04, 0.01, -0.015, 0.02])  # ~3 deg, ~2.7 cm: inside ICP's basin


def _levels(P, Q, voxels):
    src = [make_level(P, v, normal_radius_factor=None, spacing=0.005) for v in voxels]
    tgt = [make_level(Q, v, normal_radius_factor=None, spacing=0.005) for v in voxels]
    return src, tgt


@pytest.mark.parametrize("method", ["point_to_plane", "point_to_point", "gicp"])
@pytest.mark.parametrize("kernel", ["none", "huber", "tukey"])
def test_methods_and_kernels_recover_known_motion(rng, method, kernel):
    Q = asymmetric_shape(rng, 8000)
    P = apply(np.linalg.inv(SMALL), Q) + rng.normal(scale=0.002, size=Q.shape)
    levels = (IcpLevel(0.04, max_correspondence_distance=0.1), IcpLevel(0.02), IcpLevel(0.01, max_iterations=60))
    s, t = _levels(P, Q, [lv.voxel for lv in levels])
    res = refine_levels(s, t, levels, T_init=np.eye(4), method=method, kernel=kernel)
    assert_pose_close(res.T_target_source, SMALL, rot_tol_deg=0.3, trans_tol=0.003)
    assert len(res.levels) == 3 and all(lv.iterations >= 1 for lv in res.levels)
    assert all(lv.reason in ("transform_change", "relative_change", "max_iterations") for lv in res.levels)


def test_robust_kernel_resists_outliers_plain_does_not(rng):
    Q = asymmetric_shape(rng, 8000)
    P = apply(np.linalg.inv(SMALL), Q)
    # 30 % of the source is a slab of junk a few cm off the surface, inside the correspondence gate
    junk = P[rng.random(len(P)) < 0.3] + np.array([0.0, 0.0, 0.03])
    P = np.vstack([P, junk])
    levels = (IcpLevel(0.02, max_correspondence_distance=0.06, max_iterations=60),)
    s, t = _levels(P, Q, [0.02])
    errs = {}
    for kernel in ("none", "tukey"):
        r = refine_levels(s, t, levels, T_init=np.eye(4), method="point_to_plane", kernel=kernel)
        D = np.linalg.inv(SMALL) @ r.T_target_source
        errs[kernel] = np.linalg.norm(D[:3, 3])
    assert errs["tukey"] < 0.004 < errs["none"]


def test_trimmed_icp_on_partial_overlap(rng):
    Q = asymmetric_shape(rng, 8000)
    P = apply(np.linalg.inv(SMALL), Q[Q[:, 0] < 0.6])  # the source sees only part of the target
    Q = Q[Q[:, 0] > 0.2]  # and the target only part of the source
    levels = (IcpLevel(0.04, max_correspondence_distance=0.1), IcpLevel(0.01, max_iterations=60))
    s, t = _levels(P, Q, [0.04, 0.01])
    r = refine_levels(s, t, levels, T_init=np.eye(4), method="point_to_plane", kernel="none", trim=0.6)
    assert_pose_close(r.T_target_source, SMALL, rot_tol_deg=0.3, trans_tol=0.003)


def test_stop_reasons_are_reported(rng):
    Q = asymmetric_shape(rng, 4000)
    P = apply(np.linalg.inv(SMALL), Q)
    s, t = _levels(P, Q, [0.02])
    capped = refine_levels(s, t, (IcpLevel(0.02, max_correspondence_distance=0.1, max_iterations=1),), T_init=np.eye(4))
    assert capped.levels[0].reason == "max_iterations" and capped.levels[0].iterations == 1
    done = refine_levels(
        s,
        t,
        (IcpLevel(0.02, max_correspondence_distance=0.1, max_iterations=200),),
        T_init=np.eye(4),
        convergence=Convergence(translation=1e-4, rotation_deg=1e-4),
    )
    assert done.levels[0].reason in ("transform_change", "relative_change") and done.levels[0].iterations < 200
    far = refine_levels(
        s, t, (IcpLevel(0.02, max_correspondence_distance=0.001),), T_init=exp_se3([0, 0, 0, 5.0, 0, 0])
    )
    assert far.levels[0].reason == "too_few_correspondences"


def test_kernel_weights_shapes():
    r = np.array([0.0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(kernel_weights(r, "none", 1.0), 1.0)
    np.testing.assert_allclose(kernel_weights(r, "huber", 1.0), [1, 1, 1, 0.5])
    np.testing.assert_allclose(kernel_weights(r, "tukey", 1.0), [1, 0.5625, 0, 0])


@pytest.mark.parametrize("method", ["point_to_point", "gicp"])
def test_align_with_other_methods_on_real_pair(bunny, bunny_gt, method):
    r = align(bunny("bun045"), bunny("bun000"), config=AlignConfig(method=method))
    assert r.status == "ok", r.reason
    assert r.method == method
    assert_pose_close(r.T_target_source, bunny_gt("bun045", "bun000"), rot_tol_deg=1.0, trans_tol=0.001)
