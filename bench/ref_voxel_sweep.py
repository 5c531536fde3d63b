"""How the Open3D reference's voxel sizes in bench/cases.py were chosen: its success count per
voxel on each family (all variants), so "well-chosen" is reproducible: the voxel with the most
successes, ties broken by the faster.

    python bench/ref_voxel_sweep.py [--trials 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import bunny_cases, lidar_cases, threedmatch_cases
from bench.reference import open3d_reference
from scanqc.registration.transforms import pose_error

SWEEP = {
    "bunny": (lambda n: bunny_cases(n), (0.002, 0.003, 0.004, 0.005, 0.008)),
    "3dmatch": (lambda n: threedmatch_cases(3 * n), (0.025, 0.05, 0.08)),
    "lidar": (lambda n: lidar_cases(3 * n), (0.25, 0.5, 1.0, 2.0)),
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=2)
    args = ap.parse_args()
    for fam, (make, voxels) in SWEEP.items():
        cases = make(args.trials)
        for v in voxels:
            ok = total_s = 0.0
            for c in cases:
                T, _, t = open3d_reference(c.source, c.target, v)
                e = pose_error(T, c.T_gt)
                ok += e[0] < c.rot_tol_deg and e[1] < c.trans_tol
                total_s += t
            print(f"{fam:8s} voxel {v:<6g} success {int(ok)}/{len(cases)}  time {total_s:6.2f}s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
