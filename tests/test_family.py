"""The ICP family beyond point-to-plane: colored ICP and NDT on real RGB-D frames with
motion-capture poses (samples/rgbd/tum_pairs), NDT on the real bunny scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import AlignConfig, align
from scanqc.registration.errors import InputError
from scanqc.registration.io.rgbd import intrinsics, read_frame
from scanqc.registration.transforms import invert, rotation_angle_deg

from .conftest import BUNNY_ROT_DEG, BUNNY_TRANS, assert_pose_close

TUM = Path(__file__).resolve().parents[1] / "samples" / "rgbd" / "tum_pairs"
FR1 = (517.3, 516.5, 318.6, 255.3)


def tum_pose(path: Path) -> np.ndarray:
    """Camera-to-world from a TUM line ``tx ty tz qx qy qz qw`` (quaternion normalised)."""
    t = np.loadtxt(path)
    x, y, z, w = t[3:] / np.linalg.norm(t[3:])
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = t[:3]
    return T


@pytest.fixture(scope="module")
def frames():
    K = intrinsics(*FR1)
    return {
        k: (
            read_frame(TUM / f"{k}_rgb.png", TUM / f"{k}_depth.png", K, depth_scale=5000.0, stride=2),
            tum_pose(TUM / f"{k}_pose.txt"),
        )
        for k in "ABC"
    }


def _errors(T, gt, at):
    E = invert(gt) @ T
    return rotation_angle_deg(E[:3, :3]), float(np.linalg.norm(E[:3, :3] @ at + E[:3, 3] - at))


@pytest.mark.parametrize("method", ["point_to_plane", "colored", "gicp", "ndt"])
@pytest.mark.parametrize("pair", ["BC", "AB", "AC"])
def test_rgbd_pairs_land_within_the_mocap_poses(frames, method, pair):
    """The issue's bar: within 0.8 deg and 20 mm at the cloud's centroid (the identity is 1.0-2.4 deg
    and 43-91 mm off), from the global stage, as `scanqc align` would run them."""
    (src, Ps), (tgt, Pt) = frames[pair[0]], frames[pair[1]]
    r = align(src, tgt, config=AlignConfig(method=method))
    assert r.ok, r.reason
    rot, trans = _errors(r.T_target_source, invert(Pt) @ Ps, src.points.mean(0))
    assert rot < 0.8 and trans < 0.020, (rot, trans)
    assert r.method == method and all(lv.iterations >= 1 for lv in r.icp_levels)


def test_colored_icp_without_colours_is_refused(bunny):
    with pytest.raises(InputError, match="colours"):
        align(bunny("bun045"), bunny("bun000"), config=AlignConfig(method="colored"))


def test_ndt_on_the_bunny(bunny, bunny_gt):
    r = align(bunny("bun045"), bunny("bun000"), config=AlignConfig(method="ndt"))
    assert r.ok, r.reason
    assert_pose_close(r.T_target_source, bunny_gt("bun045", "bun000"), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS)


@pytest.mark.parametrize("global_method", ["fgr", "certified"])
def test_global_methods_on_the_bunny(bunny, bunny_gt, global_method):
    r = align(bunny("bun045"), bunny("bun000"), config=AlignConfig(global_method=global_method))
    assert r.ok, r.reason
    assert_pose_close(r.T_target_source, bunny_gt("bun045", "bun000"), rot_tol_deg=BUNNY_ROT_DEG, trans_tol=BUNNY_TRANS)
    g = r.to_dict()["global"]
    assert g["method"] == global_method
    if global_method == "certified":
        c = g["certificate"]
        assert c["certified"] and c["closed"] and c["explained"] > c["bound"]  # no distant rotation does as well
        assert c["clique"] >= 6 and "explains more than" in c["reason"]


def test_certified_refuses_what_it_cannot_prove(bunny):
    """Matches that carry no information (the target's features shuffled) leave no clique worth
    the name, or a rotation bound the pose does not meet: refused with the reason, never a pose."""
    from scanqc.registration.pairwise.certified import certified_pose

    rng = np.random.default_rng(0)
    S = bunny("bun045").points[::20]
    T = bunny("bun000").points[::20]
    F_s = rng.random((len(S), 33))
    F_t = rng.random((len(T), 33))
    _, cert = certified_pose(S, T, F_s, F_t, 0.002, seed=0)
    assert not cert.certified and cert.reason
    r = align(bunny("bun180"), bunny("bun000"), config=AlignConfig(global_method="certified"))
    assert r.status == "failed" and r.reason  # no true pose between front and back
