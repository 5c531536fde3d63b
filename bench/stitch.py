"""Multi-scan stitching: ours vs Open3D's multiway-registration pipeline, side by side, same run.

Each trial moves every scan by a seeded random rigid motion and shuffles the order, then:

- ours: ``scanqc.registration.multiview`` (FPFH similarity -> global registration of the most similar
  pairs -> cycle-consistent tree -> ICP loop closures -> pose graph -> multi-view ICP), no fusion
  in the timed run (fusion is timed separately);
- reference: Open3D's multiway registration with global registration for every pair, as its
  tutorials document it: all N(N-1)/2 pairs get FPFH + RANSAC (100000, 0.999) + point-to-plane
  ICP at 1.5 voxel, an edge is valid when the reconstruction system's check passes (fitness and
  ``information[5, 5] / min(n) >= 0.3``), a breadth-first tree over valid edges gives the initial
  poses and the certain edges, every other valid edge is an uncertain loop closure, then
  ``global_optimization`` (Levenberg-Marquardt, edge_prune_threshold 0.25, reference node 0).
  It is handed the voxel (5 mm) that bench/ref_voxel_sweep.py found best for bunny pairs.

Errors are against the ground-truth .conf poses, relative to the first scan of the shuffled order:
rotation angle, and translation at each scan's centroid (the frame origins are moved at random).

    python bench/stitch.py [--trials 3] [--sets bunny,dragon] [--fuse]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import DATA, _rigid
from scanqc.registration import PointCloud, load_points
from scanqc.registration.config import StitchConfig
from scanqc.registration.multiview import stitch
from scanqc.registration.transforms import apply, invert, pose_error, read_stanford_conf

SETS = {
    "bunny": (
        "stanford_bunny",
        "bun.conf",
        ["bun000", "bun045", "bun090", "bun180", "bun270", "bun315", "chin", "ear_back", "top2", "top3"],
        1.0,
        0.001,
    ),
    "dragon": (
        "stanford_dragon",
        "dragonStandRight.conf",
        ["dragonStandRight_0", "dragonStandRight_24", "dragonStandRight_48"],
        1.0,
        0.002,
    ),
}


def make_trial(set_name: str, seed: int):
    folder, conf, names, rot_tol, trans_tol = SETS[set_name]
    gt = read_stanford_conf(str(DATA / folder / conf))
    rng = np.random.default_rng(seed)
    order = [names[k] for k in rng.permutation(len(names))]
    clouds, truth, centre = [], {}, {}
    for nm in order:
        P = load_points(DATA / folder / f"{nm}.ply").points
        M = _rigid(rng, P, max_shift=0.1)
        clouds.append(PointCloud(apply(M, P), name=f"{nm}.ply"))
        centre[f"{nm}.ply"] = clouds[-1].points.mean(axis=0)
        truth[f"{nm}.ply"] = gt[f"{nm}.ply"] @ invert(M)  # true T_world(conf)_scan of the moved scan
    first = f"{order[0]}.ply"
    rel = {k: invert(truth[first]) @ T for k, T in truth.items()}  # truth in the first scan's frame
    return clouds, rel, centre, rot_tol, trans_tol, truth[first]


def errors(poses: dict, rel: dict, centre: dict) -> dict:
    """Per scan (rotation error deg, translation error at the scan's centroid): where the scan's
    centre lands vs where it should, so the figure does not depend on how far the (randomly
    moved) frame origin lies from the points."""
    out = {}
    for k in rel:
        if k not in poses:
            out[k] = (np.inf, np.inf)
            continue
        rot, _ = pose_error(poses[k], rel[k])
        c = centre[k][None]
        out[k] = (rot, float(np.linalg.norm(apply(poses[k], c) - apply(rel[k], c))))
    return out


def mesh_vs_zipper(mesh, T_conf_world):
    """Unsigned distances fused mesh -> Stanford's zippered reconstruction (in the conf world) and back."""
    from scanqc.registration import Mesh, load_mesh
    from scanqc.registration.inspection.deviation import Surface

    zipper = load_mesh(DATA / "stanford_bunny" / "reconstruction" / "bun_zipper.ply")
    ours = Mesh(apply(T_conf_world, mesh.vertices), mesh.faces)
    fwd = Surface(zipper).signed_distance(ours.vertices).distance
    back = Surface(ours).signed_distance(zipper.vertices).distance
    return fwd, back


def open3d_multiway(clouds: list[PointCloud], voxel: float, seed: int = 0):
    from scanqc.registration.kernels.o3d import o3d

    m = o3d()
    R = m.pipelines.registration
    t0 = time.perf_counter()
    m.utility.random.seed(seed)
    downs, feats = [], []
    for c in clouds:
        pc = m.geometry.PointCloud(m.utility.Vector3dVector(c.points)).voxel_down_sample(voxel)
        pc.estimate_normals(m.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        downs.append(pc)
        feats.append(R.compute_fpfh_feature(pc, m.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)))
    n = len(clouds)
    dist = 1.5 * voxel
    valid = {}
    for s in range(n):
        for t in range(s + 1, n):
            g = R.registration_ransac_based_on_feature_matching(
                downs[s],
                downs[t],
                feats[s],
                feats[t],
                True,
                dist,
                R.TransformationEstimationPointToPoint(False),
                3,
                [R.CorrespondenceCheckerBasedOnEdgeLength(0.9), R.CorrespondenceCheckerBasedOnDistance(dist)],
                R.RANSACConvergenceCriteria(100000, 0.999),
            )
            icp = R.registration_icp(
                downs[s], downs[t], dist, g.transformation, R.TransformationEstimationPointToPlane()
            )
            T = np.asarray(icp.transformation)
            info = np.asarray(R.get_information_matrix_from_point_clouds(downs[s], downs[t], dist, T))
            if icp.fitness > 0 and info[5, 5] / min(len(downs[s].points), len(downs[t].points)) >= 0.3:
                valid[(s, t)] = (T, info)
    # breadth-first tree from node 0 over the valid edges: initial poses and certain edges
    poses = {0: np.eye(4)}
    tree = set()
    frontier = [0]
    while frontier:
        a = frontier.pop(0)
        for (s, t), (T, _) in valid.items():
            if s == a and t not in poses:
                poses[t] = poses[s] @ invert(T)
                tree.add((s, t))
                frontier.append(t)
            elif t == a and s not in poses:
                poses[s] = poses[t] @ T
                tree.add((s, t))
                frontier.append(s)
    pg = R.PoseGraph()
    for k in range(n):
        pg.nodes.append(R.PoseGraphNode(poses.get(k, np.eye(4))))
    for (s, t), (T, info) in valid.items():
        pg.edges.append(R.PoseGraphEdge(s, t, T, info, uncertain=(s, t) not in tree))
    R.global_optimization(
        pg,
        R.GlobalOptimizationLevenbergMarquardt(),
        R.GlobalOptimizationConvergenceCriteria(),
        R.GlobalOptimizationOption(max_correspondence_distance=dist, edge_prune_threshold=0.25, reference_node=0),
    )
    out = {clouds[k].name: np.asarray(pg.nodes[k].pose) for k in range(n) if k in poses}
    return out, time.perf_counter() - t0, len(valid), n * (n - 1) // 2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--sets", default="bunny,dragon")
    ap.add_argument("--fuse", action="store_true", help="also time TSDF fusion on the first trial of each set")
    ap.add_argument("--ref-voxel", type=float, default=0.005)
    a = ap.parse_args()
    rows = []
    from scanqc.registration.kernels.o3d import o3d

    o3d()  # import Open3D before any timing (both pipelines use it)
    print(
        f"{'set':7s} {'trial':>5s} {'scans':>5s}  {'ours ok':>7s} {'max deg':>8s} {'max mm':>7s} {'s':>6s}   "
        f"{'ref ok':>6s} {'max deg':>8s} {'max mm':>7s} {'s':>6s}  ratio  pairs (ours / ref)"
    )
    for set_name in a.sets.split(","):
        for trial in range(a.trials):
            clouds, rel, centre, rt, tt, T_conf_world = make_trial(set_name, 1000 + trial)
            t0 = time.perf_counter()
            res = stitch(clouds, config=StitchConfig(fusion="none"), seed=trial)
            # registration only, as the reference: without writing the merged cloud
            ours_s = time.perf_counter() - t0 - res.timings["merge_s"] - res.timings["fusion_s"]
            eo = errors(res.poses, rel, centre)
            ref_poses, ref_s, ref_valid, ref_pairs = open3d_multiway(clouds, a.ref_voxel, seed=trial)
            er = errors(ref_poses, rel, centre)

            def summ(e):
                ok = sum(r < rt and t < tt for r, t in e.values())
                return ok, max(r for r, _ in e.values()), 1000 * max(t for _, t in e.values())

            o, r = summ(eo), summ(er)
            n_global = sum(e.kind == "global" for e in res.edges)
            n_joint = sum(
                e.final_fitness is not None and (e.kind == "overlap" or e.status == "kept") for e in res.edges
            )
            rows.append((set_name, ours_s, ref_s, o[0], r[0], len(clouds)))
            print(
                f"{set_name:7s} {trial:5d} {len(clouds):5d}  {o[0]:7d} {o[1]:8.3f} {o[2]:7.3f} {ours_s:6.2f}   "
                f"{r[0]:6d} {r[1]:8.3f} {r[2]:7.3f} {ref_s:6.2f}  {ours_s / ref_s:5.2f}  "
                f"{n_global} RANSAC, {n_joint} joint / {ref_pairs} RANSAC",
                flush=True,
            )
            if a.fuse and trial == 0:
                t0 = time.perf_counter()
                fres = stitch(clouds, config=StitchConfig(fusion="tsdf"), seed=trial)
                msg = (
                    f"        with TSDF fusion: {time.perf_counter() - t0:.2f} s total, fusion "
                    f"{fres.timings['fusion_s']:.2f} s, "
                    f"{len(fres.mesh.faces)} triangles"
                )
                if set_name == "bunny":
                    fwd, back = mesh_vs_zipper(fres.mesh, T_conf_world)
                    msg += (
                        f"; to bun_zipper: mean {1000 * fwd.mean():.3f} mm; zipper to ours: median "
                        f"{1000 * np.median(back):.3f} mm"
                    )
                print(msg, flush=True)
    print()
    for set_name in a.sets.split(","):
        sel = [r for r in rows if r[0] == set_name]
        if sel:
            ours = sum(r[1] for r in sel)
            ref = sum(r[2] for r in sel)
            print(
                f"{set_name}: ours placed {sum(r[3] for r in sel)}/{sum(r[5] for r in sel)} within tolerance, "
                f"reference {sum(r[4] for r in sel)}/{sum(r[5] for r in sel)}; time {ours:.1f} s vs {ref:.1f} s, "
                f"ratio {ours / ref:.2f}"
            )


if __name__ == "__main__":
    main()
