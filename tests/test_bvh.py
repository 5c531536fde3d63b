"""The compiled bounding-volume hierarchy (scanqc.registration.kernels.bvh) against an independent brute force:
exact closest points anywhere, the ``within`` bound, and the meshes that stress its build."""

import numpy as np
import pytest

from scanqc.registration import load_mesh
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.kernels.bvh import MIDPOINT_LEVELS, TriangleTree

from . import brute
from .conftest import SAMPLES


def _check(T, P, within=np.inf):
    """The tree's answer equals the brute force's nearest distance, and its closest point is on its triangle."""
    V, F = T.reshape(-1, 3), np.arange(3 * len(T)).reshape(-1, 3)
    face, q, w = TriangleTree(T).nearest(P, within)
    want = brute.unsigned_distance(P, V, F)
    hit = want < within
    assert np.array_equal(face >= 0, hit)
    np.testing.assert_allclose(np.linalg.norm(P[hit] - q[hit], axis=1), want[hit], rtol=0, atol=1e-9 * np.ptp(V))
    np.testing.assert_allclose(np.einsum("ij,ijk->ik", w[hit], T[face[hit]]), q[hit], atol=1e-9 * np.ptp(V))
    np.testing.assert_allclose(w[hit].sum(1), 1.0, atol=1e-12)
    return face


@pytest.mark.parametrize("name", ["featuretype.STL", "plate_holes.STL"])
def test_real_cad_far_and_near_points_match_brute_force(rng, name):
    cad = load_mesh(SAMPLES / "cad" / name)
    T = cad.vertices[cad.faces]
    lo, hi = cad.vertices.min(0), cad.vertices.max(0)
    near = cad.sample_points(float(np.sqrt(cad.area / 300)), seed=2).points[:300]
    P = np.vstack(
        [
            near + rng.normal(scale=0.01 * np.ptp(hi - lo), size=near.shape),
            rng.uniform(lo - (hi - lo), hi + (hi - lo), (300, 3)),
        ]
    )
    _check(T, P)
    _check(T, P, within=0.05 * float(np.linalg.norm(hi - lo)))  # most far points have nothing that near


def test_meshes_that_stress_the_build(rng):
    """Triangles with one centroid (the median split), one triangle, and a chain of triangles each
    twice as far as the last (midpoint splits peel one off at a time: the depth bound holds)."""
    one = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    _check(one, rng.normal(size=(50, 3)))
    same = np.repeat(one, 40, axis=0) + rng.normal(scale=1e-3, size=(40, 3, 3)) * [1, 1, 0]
    same -= same.mean(1, keepdims=True) - same.mean((0, 1))  # every centroid the same point
    _check(same, rng.normal(size=(50, 3)))
    chain = np.array([one[0] * 0.1 + [2.0**k, 0, 0] for k in range(MIDPOINT_LEVELS + 40)])
    P = np.vstack([chain.mean(1) + rng.normal(scale=0.5, size=(len(chain), 3)), rng.normal(size=(20, 3)) * 1e12])
    _check(chain, P)


def test_the_surface_far_points_are_exact_float64():
    """Points beyond the grid's reach go to the hierarchy: exact to 1e-9 of the part (Open3D's
    float32 BVH, used before, was off by up to ~1e-5 of it here)."""
    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    s = Surface(cad)
    ext = float(np.linalg.norm(np.ptp(cad.vertices, axis=0)))
    P = cad.vertices.mean(0) + np.random.default_rng(5).normal(size=(400, 3)) * ext
    c = s.closest(P)
    assert np.all(c["face"] >= 0)
    want = brute.unsigned_distance(P, cad.vertices, cad.faces)
    np.testing.assert_allclose(np.linalg.norm(c["local"] - c["q"], axis=1), want, rtol=0, atol=1e-9 * ext)
    gated = s.closest(P, within=0.1 * ext)
    assert np.array_equal(gated["face"] >= 0, want < 0.1 * ext)


def test_degenerate_triangles_answer_with_their_edges():
    """A triangle with two equal corners is a segment, one with three collinear corners too: the closest
    point is on it (no division by a zero edge, no answer missing), in the grid and in the hierarchy."""
    segment = np.array([[[0.0, 0, 0], [0, 0, 0], [0, 1, 0]], [[5.0, 0, 0], [5, 1, 0], [5, 2, 0]]])
    P = np.array([[0.3, 0.5, 0.2], [0.0, -1.0, 0.0], [0.2, 1.5, 0.0], [4.0, 1.5, 0.0], [5.0, 3.0, 1.0]])
    want = np.array([np.hypot(0.3, 0.2), 1.0, np.hypot(0.2, 0.5), 1.0, np.sqrt(2.0)])
    face, q, w = TriangleTree(segment).nearest(P)
    np.testing.assert_allclose(np.linalg.norm(P - q, axis=1), want, atol=1e-12)
    assert face.tolist() == [0, 0, 0, 1, 1]


@pytest.mark.parametrize("name", ["featuretype.STL", "idler_riser.STL"])
def test_ray_parity_is_the_winding_number(rng, name):
    """The hierarchy's inside test (three rays, the majority) against the generalized winding number of a
    closed mesh, on points all through its box and close to its surface."""
    cad = load_mesh(SAMPLES / "cad" / name)
    V, F = cad.vertices, cad.faces
    lo, hi = V.min(0), V.max(0)
    near = cad.sample_points(float(np.sqrt(cad.area / 400)), seed=4).points[:400]
    P = np.vstack(
        [
            rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (600, 3)),
            near + rng.normal(scale=1e-3 * np.ptp(V), size=near.shape),
        ]
    )
    want = brute.winding_number(P, V, F) > 0.5
    got = TriangleTree(V[F]).inside(P)
    assert want.any() and (~want).any()
    np.testing.assert_array_equal(got, want)
