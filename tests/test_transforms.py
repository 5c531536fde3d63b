import numpy as np
import pytest
from scipy.spatial import cKDTree

from scanqc.registration.errors import ParameterError
from scanqc.registration.transforms import (
    apply,
    as_transform,
    exp_se3,
    invert,
    make_transform,
    pose_error,
    quat_xyzw_to_matrix,
    random_rotation,
)


def test_apply_invert_roundtrip(rng):
    T = make_transform(random_rotation(rng), rng.normal(size=3))
    P = rng.normal(size=(100, 3))
    np.testing.assert_allclose(apply(invert(T), apply(T, P)), P, atol=1e-12)
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)


def test_composition_follows_frame_names(rng):
    T_a_b = make_transform(random_rotation(rng), rng.normal(size=3))
    T_b_c = make_transform(random_rotation(rng), rng.normal(size=3))
    P_c = rng.normal(size=(10, 3))
    np.testing.assert_allclose(apply(T_a_b @ T_b_c, P_c), apply(T_a_b, apply(T_b_c, P_c)), atol=1e-12)


def test_pose_error_known_values():
    T = make_transform(exp_se3([0, 0, np.radians(10), 0, 0, 0])[:3, :3], [0.3, 0.4, 0])
    rot, trans = pose_error(T, np.eye(4))
    assert rot == pytest.approx(10.0, abs=1e-9)
    assert trans == pytest.approx(0.5, abs=1e-12)


def test_quaternion_matches_scipy(rng):
    from scipy.spatial.transform import Rotation

    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    np.testing.assert_allclose(quat_xyzw_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)


@pytest.mark.parametrize(
    "bad", [np.eye(3), np.full((4, 4), np.nan), np.diag([1.0, 1.0, -1.0, 1.0]), np.diag([2.0, 1.0, 1.0, 1.0])]
)
def test_as_transform_rejects_non_rigid(bad):
    with pytest.raises(ParameterError):
        as_transform(bad)


def test_bunny_conf_convention(bunny, bunny_gt):
    """The shared data's verified figure: with the conf poses, bun045 lies a mean 0.79 mm from bun000."""
    s, t = bunny("bun045").points, bunny("bun000").points
    d, _ = cKDTree(t).query(apply(bunny_gt("bun045", "bun000"), s), workers=-1)
    assert np.mean(d) == pytest.approx(0.000789, abs=0.00005)
    assert np.mean(d < 0.001) > 0.9
