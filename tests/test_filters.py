"""The preprocessing that left Open3D for our KD-tree (scanqc.registration.cloud.neighbors.Tree, small_gicp's): the
outlier
filters keep exactly Open3D's points, and the ICP levels' k-nearest normals are Open3D's planes, on real scans
(a bunny scan, the dragon's, a CAD part's samples with strays added) at the voxels the pipeline uses."""

import numpy as np
import pytest

from scanqc.registration import AlignConfig, load_mesh, load_points, prepare
from scanqc.registration.cloud.level import CloudLevel
from scanqc.registration.cloud.normals import estimate_normals
from scanqc.registration.cloud.preprocess import remove_outliers, voxel_downsample
from scanqc.registration.kernels.o3d import cloud, o3d
from scanqc.registration.pairwise.pipeline import choose_voxel

from .conftest import SAMPLES


def _open3d_filters(P, radius, neighbors=20, std_ratio=2.5, min_neighbors=4):
    keep = np.arange(len(P))
    _, idx = cloud(P).remove_radius_outlier(nb_points=min_neighbors + 1, radius=float(radius))
    keep = keep[np.asarray(idx, dtype=np.int64)]
    _, idx = cloud(P[keep]).remove_statistical_outlier(nb_neighbors=neighbors, std_ratio=std_ratio)
    return keep[np.asarray(idx, dtype=np.int64)]


def _scan(what, rng):
    if what == "plate_holes+strays":
        mesh = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
        P = mesh.sample_points(float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) / 300).points
        return np.vstack([P, rng.uniform(P.min(0), P.max(0), size=(300, 3))])
    if what == "dragon":
        return load_points(SAMPLES / "dragon" / "dragonStandRight_0.ply").points
    return load_points(SAMPLES / "bunny" / f"{what}.ply").points


@pytest.mark.parametrize("what", ["bun000", "bun270", "dragon", "plate_holes+strays"])
def test_outlier_filters_keep_open3d_s_points_exactly(what, rng):
    src = prepare(_scan(what, rng))
    V = choose_voxel(src, src, AlignConfig())
    for v in (V / 2, V, 1.5 * V):
        P = voxel_downsample(src.points, v)[0]
        ours = remove_outliers(P, radius=2.0 * v)
        assert np.array_equal(ours, _open3d_filters(P, 2.0 * v))
        assert 0.5 * len(P) < len(ours) <= len(P)


@pytest.mark.parametrize("what", ["bun000", "dragon"])
def test_knn_normals_on_the_tree_are_open3d_s_planes(what, rng):
    src = prepare(_scan(what, rng))
    V = choose_voxel(src, src, AlignConfig())
    m = o3d()
    for v in (V / 4, V / 2):
        P = voxel_downsample(src.points, v)[0]
        lv = CloudLevel(v, P, None)
        ours = lv.normals
        pc = cloud(P)
        pc.estimate_normals(m.geometry.KDTreeSearchParamKNN(knn=20))
        cos = np.abs(np.einsum("ij,ij->i", ours, np.asarray(pc.normals)))
        np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-9)
        assert np.median(cos) > 1 - 1e-12 and np.quantile(cos, 0.999) > 1 - 1e-9 and cos.min() > 0.99
        # the orientation rule is the same either way: away from the centroid
        out = np.einsum("ij,ij->i", ours, P - P.mean(0))
        assert np.all(out >= 0) and np.array_equal(
            np.sign(out), np.sign(np.einsum("ij,ij->i", estimate_normals(P, None, max_nn=20), P - P.mean(0)))
        )
