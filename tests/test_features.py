"""The global stage's inputs without Open3D: our FPFH (scanqc.registration.pairwise.fpfh, C kernel and numpy path), ball
normals and voxel grid (scanqc.registration.cloud.preprocess), each against Open3D's own call on the same points, on a
real
scan and on a symmetric CAD part's samples (where near ties between features decide the matches)."""

import numpy as np
import pytest

import scanqc.registration.pairwise.fpfh as features
from scanqc.registration import AlignConfig, load_mesh, prepare
from scanqc.registration.cloud.neighbors import Tree
from scanqc.registration.cloud.normals import estimate_normals
from scanqc.registration.cloud.preprocess import voxel_downsample
from scanqc.registration.kernels.native import kernel
from scanqc.registration.kernels.o3d import cloud, o3d
from scanqc.registration.pairwise.fpfh import fpfh
from scanqc.registration.pairwise.pipeline import choose_voxel

from .conftest import SAMPLES


def _legacy(points, normals, radius):
    m = o3d()
    f = m.pipelines.registration.compute_fpfh_feature(
        cloud(points, normals), m.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=100)
    )
    return np.asarray(f.data).T


def _levels(bunny, what):
    cfg = AlignConfig()
    if what == "plate_holes":
        mesh = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
        points = mesh.sample_points(float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) / 300).points
    else:
        points = bunny(what).points
    src = prepare(points, config=cfg)
    V = choose_voxel(src, src, cfg)
    return [(src.level(v, denoise=True), v) for v in (V, 1.5 * V)]


@pytest.mark.parametrize("what", ["bun090", "plate_holes"])
def test_our_fpfh_gives_open3d_s_histograms(bunny, what):
    assert kernel("fpfh") is not None, "registration/kernels/native is not built (scripts/setup.sh builds it)"
    for lv, v in _levels(bunny, what):
        ours, theirs = fpfh(lv.points, lv.normals, 5 * v, tree=lv.tree), _legacy(lv.points, lv.normals, 5 * v)
        assert ours.shape == theirs.shape == (len(lv), 33)
        assert np.abs(ours - theirs).max() < 1e-9
        assert np.allclose(ours.reshape(-1, 3, 11).sum(axis=2)[ours.any(axis=1)], 200.0)  # each third: 100 + 100


@pytest.mark.parametrize("what", ["bun090", "plate_holes"])
def test_the_numpy_fpfh_is_the_kernel_s(bunny, what, monkeypatch):
    """Where the C kernel is not built, numpy computes the same histograms: the same operations in the same order
    (division, not a reciprocal's product; each bin's edge reached the same way), so the same bins."""
    for lv, v in _levels(bunny, what):
        compiled = fpfh(lv.points, lv.normals, 5 * v)
        monkeypatch.setattr(features, "kernel", lambda name: None)
        plain = fpfh(lv.points, lv.normals, 5 * v)
        monkeypatch.undo()
        assert np.abs(plain - compiled).max() < 1e-9


def test_the_numpy_normals_are_the_kernel_s(bunny, monkeypatch):
    import scanqc.registration.kernels.native as native

    for lv, v in _levels(bunny, "bun090"):
        for radius in (2 * v, None):
            compiled = estimate_normals(lv.points, radius, max_nn=30 if radius else 20, tree=lv.tree)
            monkeypatch.setattr(native, "kernel", lambda name: None)
            plain = estimate_normals(lv.points, radius, max_nn=30 if radius else 20, tree=lv.tree)
            monkeypatch.undo()
            cos = np.abs(np.einsum("ij,ij->i", compiled, plain))
            assert cos.min() > 1 - 1e-9


def test_fpfh_of_isolated_points_and_tiny_clouds_is_zero():
    P = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    N = np.tile([0.0, 0, 1], (3, 1))
    assert not fpfh(P, N, 1.0).any()
    assert fpfh(np.zeros((0, 3)), np.zeros((0, 3)), 1.0).shape == (0, 33)


@pytest.mark.parametrize("what", ["bun090", "plate_holes"])
def test_ball_normals_are_open3d_s_planes(bunny, what):
    for lv, v in _levels(bunny, what):
        r = 2 * v
        pc = cloud(lv.points)
        pc.estimate_normals(o3d().geometry.KDTreeSearchParamHybrid(radius=r, max_nn=30))
        ours = estimate_normals(lv.points, r, max_nn=30, tree=Tree(lv.points))
        cos = np.abs(np.einsum("ij,ij->i", ours, np.asarray(pc.normals)))
        assert np.quantile(cos, 0.999) > 1 - 1e-9 and cos.min() > 0.99
        outward = np.einsum("ij,ij->i", ours, lv.points - lv.points.mean(0))
        assert (outward >= 0).all()  # each turned away from the centroid


def test_normals_face_a_given_viewpoint():
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-1, 1, (500, 2)), np.zeros(500)]
    for vp in ((0, 0, 5.0), (0, 0, -5.0)):
        N = estimate_normals(P, 0.4, viewpoint=np.array(vp))
        assert np.allclose(N[:, 2], np.sign(vp[2]))


@pytest.mark.parametrize("voxel", [0.002, 0.0037])
def test_voxel_grid_keeps_open3d_s_points(bunny, voxel):
    P = bunny("bun045").points
    N = estimate_normals(P[:5000], None, tree=Tree(P[:5000]))
    ours, ours_n = voxel_downsample(P[:5000], voxel, N)
    pc = cloud(P[:5000], N).voxel_down_sample(voxel)
    theirs, theirs_n = np.asarray(pc.points), np.asarray(pc.normals)
    assert len(ours) == len(theirs)
    d, j = Tree(theirs).query(ours)
    assert d.max() < 1e-15 and len(set(j)) == len(j)  # one to one, the same centroids to rounding
    unit = theirs_n / np.linalg.norm(theirs_n, axis=1, keepdims=True)
    assert np.abs(ours_n - unit[j]).max() < 1e-9
