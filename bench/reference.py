"""Open3D's documented global registration pipeline (the baseline every benchmark runs beside ours).

Voxel downsample -> normals (2v) -> FPFH (5v) -> RANSAC on mutual matches (1.5v, edge 0.9,
100000 iterations, 0.999) -> point-to-plane ICP on the full clouds (0.4v), as in Open3D's
"Global registration" tutorial. It needs the voxel size handed to it.
"""

from __future__ import annotations

import time

import numpy as np


def open3d_reference(
    source: np.ndarray, target: np.ndarray, voxel: float, seed: int = 0, *, global_method: str = "ransac"
) -> tuple[np.ndarray, float, float]:
    """Returns (T_target_source, fitness, seconds). ``global_method="fgr"``: Open3D's Fast Global
    Registration on the same FPFH (its tutorial's "fast global registration", 0.5v) instead of RANSAC."""
    from scanqc.registration.kernels.o3d import o3d

    m = o3d()
    R = m.pipelines.registration
    t0 = time.perf_counter()
    m.utility.random.seed(seed)
    clouds = []
    for P in (source, target):
        full = m.geometry.PointCloud(m.utility.Vector3dVector(P))
        down = full.voxel_down_sample(voxel)
        down.estimate_normals(m.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        feat = R.compute_fpfh_feature(down, m.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
        full.estimate_normals(m.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        clouds.append((full, down, feat))
    (sf, sd, sfe), (tf, td, tfe) = clouds
    dist = 1.5 * voxel
    if global_method == "fgr":
        g = R.registration_fgr_based_on_feature_matching(
            sd, td, sfe, tfe, R.FastGlobalRegistrationOption(maximum_correspondence_distance=0.5 * voxel)
        )
        r = R.registration_icp(sf, tf, 0.4 * voxel, g.transformation, R.TransformationEstimationPointToPlane())
        return np.asarray(r.transformation), float(r.fitness), time.perf_counter() - t0
    g = R.registration_ransac_based_on_feature_matching(
        sd,
        td,
        sfe,
        tfe,
        True,
        dist,
        R.TransformationEstimationPointToPoint(False),
        3,
        [R.CorrespondenceCheckerBasedOnEdgeLength(0.9), R.CorrespondenceCheckerBasedOnDistance(dist)],
        R.RANSACConvergenceCriteria(100000, 0.999),
    )
    r = R.registration_icp(sf, tf, 0.4 * voxel, g.transformation, R.TransformationEstimationPointToPlane())
    return np.asarray(r.transformation), float(r.fitness), time.perf_counter() - t0
