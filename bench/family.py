"""The ICP family side by side: ScanQC's point_to_plane, colored, gicp and ndt (and its global
starts) against Open3D's point-to-plane, colored, generalized ICP and FGR, small_gicp's GICP and
VGICP, probreg's FilterReg and KISS-ICP, on real RGB-D frames and a real LiDAR pair.

    python bench/family.py [--basin-angles 5 10 20 30 45] [--families rgbd,lidar]

References are optional imports (`pip install probreg kiss-icp` for those two); a missing one is
listed as not installed. probreg 0.3.8 has no NDT (its modules: CPD, BCPD, FilterReg, GMMTree,
L2-distance), so FilterReg stands for its line.

Families (all from the identity, as odometry starts; each with the references' voxel):
- rgbd (2 cm): the three TUM pairs of samples/rgbd/tum_pairs (motion-capture poses, fr1
  calibration) and the four consecutive pairs of samples/rgbd/redwood_livingroom1 (trajectory.log);
  success within 0.8 deg and 20 mm at the cloud's centroid;
- lidar (1 m): the small_gicp pair of ../shared/data/registration_pairs (0.7 deg, 0.5 m apart);
  success within 0.5 deg and 0.1 m.
Per method and family: success, median errors and time; the time of one iteration at 10,000 points
(ten iterations of one level, no early stop; rgbd only) and the convergence basin on the family's
first case (the largest initial rotation about the centroid, three random axes each, from which
all three runs succeed). The global starts (ScanQC ransac / fgr, Open3D FGR + ICP) do not use the
initial pose: their basin is the whole sphere ("global").
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from scanqc.registration import AlignConfig, align  # noqa: E402
from scanqc.registration.transforms import exp_se3, invert, make_transform, rotation_angle_deg  # noqa: E402

OURS = ("point_to_plane", "colored", "gicp", "ndt")
OURS_GLOBAL = ("ransac", "fgr")
REFS = (
    "o3d point_to_plane",
    "o3d colored",
    "o3d gicp",
    "o3d fgr",
    "small_gicp GICP",
    "small_gicp VGICP",
    "probreg FilterReg",
    "kiss-icp",
)
GLOBAL = {f"ScanQC {g}" for g in OURS_GLOBAL} | {"o3d fgr"}


@dataclass(frozen=True)
class Family:
    name: str
    voxel: float  # the references' voxel (their clouds are downsampled at half of it)
    rot_tol: float
    trans_tol: float
    cases: list  # (label, source PointCloud, target PointCloud, true T_target_source)


def rgbd_family() -> Family:
    from scanqc.registration.io.rgbd import intrinsics, read_frame
    from scanqc.registration.rgbd.reconstruct import find_sequence
    from tests.test_family import TUM, tum_pose
    from tests.test_rgbd import REDWOOD, read_log

    K = intrinsics(517.3, 516.5, 318.6, 255.3)
    tum = {
        k: (
            read_frame(TUM / f"{k}_rgb.png", TUM / f"{k}_depth.png", K, depth_scale=5000.0, stride=2),
            tum_pose(TUM / f"{k}_pose.txt"),
        )
        for k in "ABC"
    }
    out = [(f"TUM {a}->{b}", tum[a][0], tum[b][0], invert(tum[b][1]) @ tum[a][1]) for a, b in ("BC", "AB", "AC")]
    seq = find_sequence(REDWOOD)
    fr = [read_frame(f.color, f.depth, seq.K, depth_scale=seq.depth_scale, stride=2) for f in seq.frames]
    gt = read_log(REDWOOD / "trajectory.log")
    out += [(f"Redwood {k + 1}->{k}", fr[k + 1], fr[k], invert(gt[k]) @ gt[k + 1]) for k in range(len(fr) - 1)]
    return Family("rgbd", 0.02, 0.8, 0.020, out)


def lidar_family() -> Family:
    from bench.cases import DATA
    from scanqc.registration.io import load_points

    d = DATA / "registration_pairs" / "lidar_small_gicp"
    G = np.loadtxt(d / "T_target_source.txt").reshape(4, 4)
    return Family(
        "lidar", 1.0, 0.5, 0.10, [("LiDAR small_gicp", load_points(d / "source.ply"), load_points(d / "target.ply"), G)]
    )


def _o3d(cloud, voxel):
    from scanqc.registration.kernels.o3d import cloud as pc
    from scanqc.registration.kernels.o3d import o3d

    p = pc(cloud.points, colors=cloud.colors).voxel_down_sample(voxel)
    p.estimate_normals(o3d().geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    return p


def _down(cloud, voxel) -> np.ndarray:
    return np.asarray(_o3d(cloud, voxel).points)


def reference(name: str, src, tgt, T0, V: float, *, iterations: int = 30, stop: bool = True):
    """The reference's T_target_source from T0 (its own defaults, voxel V/2, gate 2.5 V)."""
    if name.startswith("small_gicp"):
        import small_gicp

        res = small_gicp.align(
            np.ascontiguousarray(tgt.points),
            np.ascontiguousarray(src.points),
            init_T_target_source=T0,
            registration_type=name.split()[1],
            downsampling_resolution=V / 2,
            max_correspondence_distance=2.5 * V,
            max_iterations=iterations,
            num_threads=2,
            voxel_resolution=2 * V,
        )
        return np.asarray(res.T_target_source)
    if name == "probreg FilterReg":
        from probreg import filterreg

        s = _down(src, V / 2) @ T0[:3, :3].T + T0[:3, 3]
        tf = filterreg.registration_filterreg(
            s, _down(tgt, V / 2), sigma2=None, update_sigma2=True, maxiter=iterations, tol=1e-6 if stop else 0.0
        ).transformation  # its README's recipe
        return make_transform(tf.rot, tf.t) @ T0
    if name == "kiss-icp":
        return _kiss(src, tgt, T0, V, iterations)
    return _open3d(name, src, tgt, T0, V, iterations, stop)


def _kiss(src, tgt, T0, V, iterations):
    """KISS-ICP's registration of a frame against a voxel map of the other, with its own recipe:
    map from the target at 0.5 voxel, source at 1.5 voxel, gate 3 sigma, kernel sigma / 3."""
    from kiss_icp.mapping import VoxelHashMap
    from kiss_icp.registration import Registration
    from kiss_icp.voxelization import voxel_down_sample

    vmap = VoxelHashMap(voxel_size=V, max_distance=1e6, max_points_per_voxel=20)
    vmap.update(voxel_down_sample(np.asarray(tgt.points, dtype=np.float64), 0.5 * V), np.eye(4))
    pts = voxel_down_sample(voxel_down_sample(np.asarray(src.points, dtype=np.float64), 0.5 * V), 1.5 * V)
    sigma = 2.5 * V / 3
    reg = Registration(max_num_iterations=max(iterations, 1), convergence_criterion=1e-4, max_num_threads=2)
    U, _, Wt = np.linalg.svd(T0[:3, :3])  # Sophus insists on a rotation orthogonal to 1e-10
    T0 = make_transform(U @ Wt, T0[:3, 3])
    return np.asarray(reg.align_points_to_map(pts, vmap, T0, 3 * sigma, sigma / 3))


def _open3d(name, src, tgt, T0, V, iterations, stop):
    from scanqc.registration.kernels.o3d import o3d

    R = o3d().pipelines.registration
    s, t = _o3d(src, V / 2), _o3d(tgt, V / 2)
    if name == "o3d fgr":  # its tutorial's pipeline: FPFH at the voxel, FGR, point-to-plane ICP
        sv, tv = _o3d(src, V), _o3d(tgt, V)
        fs, ft = (
            R.compute_fpfh_feature(p, o3d().geometry.KDTreeSearchParamHybrid(radius=5 * V, max_nn=100))
            for p in (sv, tv)
        )
        T0 = R.registration_fgr_based_on_feature_matching(
            sv, tv, fs, ft, R.FastGlobalRegistrationOption(maximum_correspondence_distance=0.5 * V)
        ).transformation
        name = "o3d point_to_plane"
    crit = R.ICPConvergenceCriteria(1e-6 if stop else 0.0, 1e-6 if stop else 0.0, iterations)
    est = {
        "o3d point_to_plane": R.TransformationEstimationPointToPlane(),
        "o3d gicp": R.TransformationEstimationForGeneralizedICP(),
        "o3d colored": R.TransformationEstimationForColoredICP(),
    }[name]
    fn = (
        R.registration_colored_icp
        if "colored" in name
        else (R.registration_generalized_icp if "gicp" in name else R.registration_icp)
    )
    return np.asarray(fn(s, t, 2.5 * V, T0, est, crit).transformation)


def ours(method: str, src, tgt, T0):
    if method.startswith("ScanQC "):  # a global start: the initial pose is not used
        r = align(src, tgt, config=AlignConfig(global_method=method.split()[1]))
    else:
        r = align(
            src,
            tgt,
            config=AlignConfig(method=method, kernel="none" if method in ("point_to_plane", "colored") else "tukey"),
            T_init=T0,
        )
    return r.T_target_source if r.ok else None


def run(method: str, src, tgt, T0, V):
    return (
        ours(method, src, tgt, T0)
        if method in OURS or method in GLOBAL and method.startswith("ScanQC")
        else (reference(method, src, tgt, T0, V))
    )


def error(T, G, at):
    if T is None:
        return float("inf"), float("inf")
    E = invert(G) @ T
    return rotation_angle_deg(E[:3, :3]), float(np.linalg.norm(E[:3, :3] @ at + E[:3, 3] - at))


def per_iteration(method: str, src, tgt, V) -> float:
    """Seconds per iteration at 10,000 source points (ten iterations of one level, no early stop)."""
    from scanqc.registration.config import Convergence, IcpLevel
    from scanqc.registration.icp import refine_levels
    from scanqc.registration.pairwise.pipeline import prepare

    if method in OURS:
        cfg = AlignConfig(method=method)
        ps, pt = prepare(src, config=cfg), prepare(tgt, config=cfg)
        lv = IcpLevel(voxel=V / 2, max_iterations=10, max_source_points=10_000)
        sl, tl = ps.level(lv.voxel), pt.level(lv.voxel)
        _ = tl.normals, (tl.color_gradients if method == "colored" else None)
        t0 = time.perf_counter()
        res = refine_levels(
            [sl], [tl], (lv,), T_init=np.eye(4), method=method, kernel="none", convergence=Convergence(0, 0, 0, 0)
        )
        return (time.perf_counter() - t0) / max(res.levels[0].iterations, 1)
    t0 = time.perf_counter()
    reference(method, src, tgt, np.eye(4), V, iterations=10, stop=False)
    return (time.perf_counter() - t0) / 10


def basin(method: str, fam: Family, angles) -> float:
    _, src, tgt, G = fam.cases[0]
    c = src.points.mean(0)
    best = 0.0
    for a in angles:
        ok = True
        for seed in range(3):
            axis = np.random.default_rng(seed).normal(size=3)
            axis /= np.linalg.norm(axis)
            R = exp_se3(np.r_[np.radians(a) * axis, 0, 0, 0])[:3, :3]
            T0 = (
                G @ make_transform(None, c) @ make_transform(R, None) @ make_transform(None, -c)
            )  # the true pose, turned by a
            rot, tr = error(run(method, src, tgt, T0, fam.voxel), G, c)
            ok &= rot < 2 * fam.rot_tol and tr < 2 * fam.trans_tol
        if not ok:
            break
        best = a
    return best


def available(method: str) -> bool:
    mod = {
        "probreg FilterReg": "probreg",
        "kiss-icp": "kiss_icp",
        "small_gicp GICP": "small_gicp",
        "small_gicp VGICP": "small_gicp",
    }
    try:
        __import__(mod.get(method, "registration"))
        return True
    except ImportError:
        return False


def row(m: str, fam: Family, angles) -> str:
    name = m if m in REFS or m.startswith("ScanQC") else f"ScanQC {m}"
    if "colored" in m and fam.cases[0][1].colors is None:
        return f"| {fam.name} | {name} | n/a (no colours) | | | | | |"
    errs, times = [], []
    for _, s, t, G in fam.cases:
        t0 = time.perf_counter()
        T = run(m, s, t, np.eye(4), fam.voxel)
        times.append(time.perf_counter() - t0)
        errs.append(error(T, G, s.points.mean(0)))
    ok = sum(r < fam.rot_tol and e < fam.trans_tol for r, e in errs)
    rot, tr = np.median([e[0] for e in errs]), np.median([e[1] for e in errs])
    it = "" if fam.name != "rgbd" or m in GLOBAL else f"{1000 * per_iteration(m, *fam.cases[0][1:3], fam.voxel):.1f} ms"
    b = "global" if m in GLOBAL else f"{basin(m, fam, angles):g}"
    return (
        f"| {fam.name} | {name} | {ok}/{len(fam.cases)} | {rot:.3f} | {1000 * tr:.1f} | {np.median(times):.2f} | "
        f"{it} | {b} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--basin-angles", type=float, nargs="+", default=[5, 10, 20, 30, 45])
    ap.add_argument("--families", default="rgbd,lidar")
    args = ap.parse_args()
    fams = {"rgbd": rgbd_family, "lidar": lidar_family}
    print("| family | method | success | median rot deg | median mm | median s | s / iteration @10k | basin deg |")
    print("|---|---|---|---|---|---|---|---|")
    for key in args.families.split(","):
        fam = fams[key]()
        for m in OURS + tuple(f"ScanQC {g}" for g in OURS_GLOBAL) + REFS:
            print(
                row(m, fam, args.basin_angles) if available(m) else f"| {fam.name} | {m} | not installed | | | | | |",
                flush=True,
            )


if __name__ == "__main__":
    main()
