"""Signed point-to-mesh distance against an independent brute force; mesh checks; statistics."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from scanqc.registration import Mesh, ParameterError, load_mesh
from scanqc.registration.inspection.deviation import Surface, check_mesh
from scanqc.registration.inspection.statistics import Tolerance, statistics, worst_regions
from scanqc.registration.transforms import apply, make_transform, random_rotation

from . import brute
from .conftest import SAMPLES


def _box(extents=(2.0, 2.0, 2.0)):
    b = trimesh.creation.box(extents=extents)
    return Mesh(b.vertices, b.faces, "box")


def _exact_box(P, half=1.0):
    q = np.abs(P) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def test_box_is_exact_everywhere_including_edges_and_corners(rng):
    P = np.vstack(
        [
            rng.uniform(-2, 2, (5000, 3)),
            np.array([[1.5, 1.5, 1.5], [1.2, 1.3, 0.0], [0.9, 0.95, 0.99], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        ]
    )
    f = Surface(_box()).signed_distance(P)
    np.testing.assert_allclose(f.signed, _exact_box(P), atol=1e-6)
    assert not f.sign_uncertain.any() and f.n_parity_disagree == 0


@pytest.mark.parametrize("name", ["featuretype.STL", "plate_holes.STL"])
def test_real_cad_matches_brute_force(rng, name):
    cad = load_mesh(SAMPLES / "cad" / name)
    lo, hi = cad.vertices.min(0), cad.vertices.max(0)
    ext = hi - lo
    near = cad.sample_points(float(np.sqrt(cad.area / 600)), seed=1).points[:600]
    P = np.vstack(
        [
            rng.uniform(lo - 0.05 * ext, hi + 0.05 * ext, (600, 3)),
            near + rng.normal(scale=0.003 * ext.max(), size=near.shape),
            cad.vertices[:100] + 1e-3 * ext.max(),
        ]
    )
    ref = brute.signed_distance(P, cad.vertices, cad.faces)
    f = Surface(cad).signed_distance(P)
    assert np.max(np.abs(f.signed - ref)) < 1e-7 * float(np.linalg.norm(ext))
    assert np.all((np.sign(f.signed) == np.sign(ref)) | (np.abs(ref) < 1e-9))


def test_inverted_mesh_is_detected_and_signs_follow_outward():
    b = _box()
    inv = Mesh(b.vertices, b.faces[:, ::-1])
    chk = check_mesh(inv)
    assert chk.inverted and "inwards" in chk.messages[0]
    P = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.5]])
    np.testing.assert_allclose(Surface(inv).signed_distance(P).signed, [-0.5, 0.5], atol=1e-6)


def test_mesh_with_a_hole_is_reported_and_its_border_flagged():
    b = _box()
    holed = Mesh(b.vertices, b.faces[2:])  # drop the two triangles of one side
    chk = check_mesh(holed)
    assert not chk.watertight and chk.boundary_edges > 0 and "not closed" in chk.messages[0]
    f = Surface(holed).signed_distance(np.array([[-1.5, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 0.0, 1.5]]))
    assert f.sign_uncertain.sum() >= 1  # the point whose closest feature is the open border


def test_flipped_face_is_detected(rng):
    b = _box()
    F = b.faces.copy()
    F[0] = F[0, ::-1]
    chk = check_mesh(Mesh(b.vertices, F))
    assert not chk.winding_consistent and any("winding" in m for m in chk.messages)


def test_statistics_known_values():
    d = np.array([-0.2, -0.05, 0.0, 0.05, 0.1, 0.3])
    s = statistics(d, Tolerance.symmetric(0.1))
    assert s.n == 6 and s.min == -0.2 and s.max == 0.3
    assert s.within_tolerance_pct == pytest.approx(100 * 4 / 6)
    assert s.above_pct == pytest.approx(100 / 6) and s.below_pct == pytest.approx(100 / 6)
    assert s.rms == pytest.approx(np.sqrt(np.mean(d**2)))
    a = statistics(d, Tolerance(0.1, -0.05))
    assert a.within_tolerance_pct == pytest.approx(100 * 4 / 6) and a.below_pct == pytest.approx(100 / 6)


@pytest.mark.parametrize("bad", [(0.1, 0.1), (-0.1, 0.1), (float("nan"), -1.0)])
def test_bad_tolerances(bad):
    with pytest.raises(ParameterError):
        Tolerance(*bad)
    with pytest.raises(ParameterError):
        Tolerance.symmetric(-0.1)


def test_regions_are_clustered_by_place_and_side(rng):
    P = rng.uniform(0, 100, (20000, 3))
    P[:, 2] = 0
    d = rng.normal(scale=0.01, size=len(P))
    a = np.linalg.norm(P[:, :2] - [20, 20], axis=1) < 5
    b = np.linalg.norm(P[:, :2] - [70, 60], axis=1) < 3
    d[a], d[b] = 0.5, -0.3
    regs = worst_regions(P, d, Tolerance.symmetric(0.1), radius=2.0)
    assert len(regs) == 2
    assert regs[0].kind == "excess" and regs[0].max_deviation == pytest.approx(0.5)
    np.testing.assert_allclose(regs[0].center[:2], [20, 20], atol=0.5)
    assert regs[1].kind == "missing" and regs[1].n_points == int(b.sum())


@settings(deadline=None, max_examples=5, derandomize=True)
@given(seed=st.integers(0, 2**16))
def test_deviation_invariant_under_the_same_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    P = cad.sample_points(0.05, seed=seed).points[:3000] + rng.normal(scale=0.01, size=(3000, 3))
    M = make_transform(random_rotation(rng), rng.uniform(-100, 100, 3))
    d0 = Surface(cad).signed_distance(P).signed
    d1 = Surface(Mesh(apply(M, cad.vertices), cad.faces)).signed_distance(apply(M, P)).signed
    np.testing.assert_allclose(d1, d0, atol=1e-6)


def test_compiled_grid_and_bvh_fallback_agree(rng):
    """The numba grid answers near points, Open3D's BVH the far ones: both paths give the same field."""
    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    s = Surface(cad)
    assert s._grid is not None
    near = cad.sample_points(0.01, seed=3).points[:20000]
    P = np.vstack([near + rng.normal(scale=0.002, size=near.shape), rng.uniform(-3, 8, (2000, 3))])
    a = s.signed_distance(P)
    grid, s._grid = s._grid, None
    try:
        b = s.signed_distance(P)
    finally:
        s._grid = grid
    np.testing.assert_allclose(a.signed, b.signed, atol=1e-6)
    assert np.mean(a.sign_uncertain != b.sign_uncertain) < 1e-3


def test_chunks_give_the_field_of_one_pass(rng, monkeypatch):
    """The field is measured chunk by chunk (bounded working memory): chunks of 997 points, far points
    (the BVH's) and edge points (the parity check's) among them, give exactly the one-pass field."""
    import scanqc.registration.inspection.deviation as D

    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    near = cad.sample_points(0.01, seed=3).points[:6000]
    P = np.vstack(
        [near + rng.normal(scale=0.002, size=near.shape), cad.vertices[:500] * 1.001, rng.uniform(-3, 8, (600, 3))]
    )
    P = P[rng.permutation(len(P))]
    holed = Mesh(cad.vertices, cad.faces[40:], "holed")  # open: its border's points are sign-uncertain
    whole = [Surface(m).signed_distance(P) for m in (cad, holed)]
    monkeypatch.setattr(D, "CHUNK", 997)
    parts = [Surface(m).signed_distance(P) for m in (cad, holed)]
    for a, b in zip(parts, whole):
        for f in ("signed", "distance", "closest", "face", "sign_uncertain"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        assert a.n_parity_disagree == b.n_parity_disagree
    assert whole[1].sign_uncertain.any() and (whole[0].distance > 1).any()  # the border and the BVH's far points


def test_the_one_pass_field_is_the_chunked_queries_field(rng, monkeypatch):
    """Near the surface one compiled pass measures every point in place; every point sent through the
    chunked path instead (grid query, then signs) gives the same field, on a closed mesh, an open one
    and one with a flipped face. Without closest points asked for, the rest is unchanged."""
    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    near = cad.sample_points(0.01, seed=3).points[:6000]
    P = np.vstack(
        [near + rng.normal(scale=0.002, size=near.shape), cad.vertices[:500] * 1.001, rng.uniform(-3, 8, (600, 3))]
    )
    flipped = cad.faces.copy()
    flipped[7] = flipped[7, ::-1]
    for mesh in (cad, Mesh(cad.vertices, cad.faces[40:], "holed"), Mesh(cad.vertices, flipped, "flipped")):
        s = Surface(mesh)
        one = s.signed_distance(P)
        bare = s.signed_distance(P, closest=False)
        with monkeypatch.context() as m:
            m.setattr(Surface, "_near", lambda self, P, *a: np.arange(len(P)))  # everything through the chunks
            chunked = s.signed_distance(P)
        for f in ("signed", "distance", "closest", "sign_uncertain"):
            np.testing.assert_array_equal(getattr(one, f), getattr(chunked, f), err_msg=f"{mesh.name}: {f}")
        assert np.mean(one.face != chunked.face) < 1e-3  # only ties: two faces at the same distance
        assert one.n_parity_disagree == chunked.n_parity_disagree
        assert bare.closest is None
        for f in ("signed", "distance", "face", "sign_uncertain"):
            np.testing.assert_array_equal(getattr(one, f), getattr(bare, f), err_msg=f)
