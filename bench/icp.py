"""Fine-registration benchmark: our multi-scale ICP loop against Open3D's `registration_icp`
(point-to-plane with the same Tukey kernel, the same levels, the same clouds and starting poses)
and small_gicp's GICP, side by side in one run.

    python bench/icp.py [--trials 5]

Each trial starts from the true pose perturbed by a random rotation of up to 5 deg and 1 cm (bunny)
or 2 deg / 0.5 m (LiDAR). Prints median rotation / translation error and total time per method.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import DATA
from scanqc.registration import AlignConfig, load_points, prepare
from scanqc.registration.icp import refine_levels
from scanqc.registration.kernels.o3d import cloud as o3d_cloud
from scanqc.registration.kernels.o3d import o3d
from scanqc.registration.pairwise.pipeline import choose_voxel, default_levels
from scanqc.registration.transforms import invert, make_transform, pose_error, random_rotation, translation


def pairs():
    from scanqc.registration.transforms import read_stanford_conf

    b = DATA / "stanford_bunny"
    poses = read_stanford_conf(str(b / "bun.conf"))
    for name in ("bun045", "bun090"):
        yield (
            f"bunny {name}",
            load_points(b / f"{name}.ply").points,
            load_points(b / "bun000.ply").points,
            invert(poses["bun000.ply"]) @ poses[f"{name}.ply"],
            5.0,
            0.01,
        )
    d = DATA / "registration_pairs" / "lidar_small_gicp"
    yield (
        "lidar",
        load_points(d / "source.ply").points,
        load_points(d / "target.ply").points,
        np.loadtxt(d / "T_target_source.txt").reshape(4, 4),
        2.0,
        0.5,
    )


def open3d_levels(src_lv, tgt_lv, levels, T):
    m = o3d()
    R = m.pipelines.registration
    for lv, s, t in zip(levels, src_lv, tgt_lv):
        est = R.TransformationEstimationPointToPlane(R.TukeyLoss(k=lv.distance))
        T = R.registration_icp(
            o3d_cloud(s.points),
            o3d_cloud(t.points, t.normals),
            lv.distance,
            T,
            est,
            R.ICPConvergenceCriteria(1e-6, 1e-6, lv.max_iterations),
        ).transformation
    return np.asarray(T)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'pair':14s} {'method':28s} {'med rot deg':>11s} {'med trans':>10s} {'time s':>8s}")
    for label, S, Tg, T_gt, max_deg, max_t in pairs():
        s, t = prepare(S), prepare(Tg)
        V = choose_voxel(s, t, AlignConfig())
        levels = default_levels(V, min(V, max(1.5 * max(s.spacing, t.spacing), V / 4)))
        s_lv, t_lv = [s.level(lv.voxel) for lv in levels], [t.level(lv.voxel) for lv in levels]
        for lv in t_lv:
            lv.normals  # noqa: B018 (computed once, outside the timings, for every method alike)
        T_loc = translation(-t.origin) @ T_gt @ translation(s.origin)
        starts = [
            T_loc
            @ make_transform(random_rotation(rng, max_angle_deg=max_deg), rng.uniform(-max_t, max_t, 3) / np.sqrt(3))
            for _ in range(args.trials)
        ]
        runs = {
            "ours point_to_plane tukey": lambda T0: refine_levels(s_lv, t_lv, levels, T_init=T0).T_target_source,
            "ours point_to_point tukey": lambda T0: (
                refine_levels(s_lv, t_lv, levels, T_init=T0, method="point_to_point").T_target_source
            ),
            "open3d point_to_plane tukey": lambda T0: open3d_levels(s_lv, t_lv, levels, T0),
            "small_gicp GICP": lambda T0: refine_levels(s_lv, t_lv, levels, T_init=T0, method="gicp").T_target_source,
        }
        for name, fn in runs.items():
            errs, t0 = [], time.perf_counter()
            for T0 in starts:
                errs.append(pose_error(fn(T0), T_loc))
            dt = time.perf_counter() - t0
            e = np.median(np.asarray(errs), axis=0)
            print(f"{label:14s} {name:28s} {e[0]:11.4f} {e[1]:10.5f} {dt:8.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
