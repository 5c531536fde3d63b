"""The global stage's features (registration.features): FPFH through Open3D's tensor call, the histograms of its
legacy call to the last bit, on a real scan and on a symmetric CAD part's samples (where near ties between
features decide the matches, so any difference would change the poses RANSAC finds)."""

import numpy as np
import pytest

from registration import AlignConfig, load_mesh, prepare
from registration._o3d import cloud, o3d
from registration.features import fpfh
from registration.pipeline import choose_voxel

from .conftest import SAMPLES


def _legacy(points, normals, radius):
    m = o3d()
    f = m.pipelines.registration.compute_fpfh_feature(cloud(points, normals),
                                                      m.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=100))
    return np.asarray(f.data).T


@pytest.mark.parametrize("what", ["bun090", "plate_holes"])
def test_our_fpfh_call_gives_open3d_s_legacy_histograms_exactly(bunny, what):
    cfg = AlignConfig()
    if what == "plate_holes":
        mesh = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
        points = mesh.sample_points(float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) / 300).points
    else:
        points = bunny(what).points
    src = prepare(points, config=cfg)
    V = choose_voxel(src, src, cfg)
    for v in (V, 1.5 * V):
        lv = src.level(v, denoise=True)
        assert np.array_equal(fpfh(lv.points, lv.normals, 5 * v), _legacy(lv.points, lv.normals, 5 * v))
