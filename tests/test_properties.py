"""Property tests (hypothesis, few examples, no deadline): identity and rigid equivariance."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scanqc.registration import align
from scanqc.registration.transforms import apply, invert, make_transform, pose_error, random_rotation

from .conftest import BUNNY

_cache = {}


def _scan(name):
    if name not in _cache:
        from scanqc.registration import load_points

        _cache[name] = load_points(BUNNY / f"{name}.ply").points
    return _cache[name]


@settings(deadline=None, max_examples=4, derandomize=True)
@given(seed=st.integers(0, 2**16), with_global=st.booleans())
def test_self_alignment_gives_identity(seed, with_global):
    P = _scan("bun045")
    rng = np.random.default_rng(seed)
    Q = P[rng.random(len(P)) < 0.5]  # a different sampling of the same surface
    r = align(P, Q, seed=seed, T_init=None if with_global else np.eye(4))
    assert r.status == "ok"
    rot, trans = pose_error(r.T_target_source, np.eye(4))
    assert rot < 0.05 and trans < 0.0002


@settings(deadline=None, max_examples=4, derandomize=True)
@given(seed=st.integers(0, 2**16))
def test_equivariance_under_rigid_motion_of_source(seed):
    """Moving the source by M moves the answer by inv(M): align(M s, t) = align(s, t) inv(M)."""
    rng = np.random.default_rng(seed)
    s, t = _scan("bun045"), _scan("bun000")
    M = make_transform(random_rotation(rng), rng.uniform(-0.2, 0.2, 3))
    base = align(s, t)
    moved = align(apply(M, s), t)
    assert base.status == moved.status == "ok"
    rot, trans = pose_error(moved.T_target_source, base.T_target_source @ invert(M))
    assert rot < 0.1 and trans < 0.0003
