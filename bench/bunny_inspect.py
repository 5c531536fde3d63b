"""Real-data inspection check: every Stanford bunny scan against the full zippered reconstruction
(bun_zipper.ply, the "nominal"), once with ScanQC's own best fit and once from the bun.conf
ground-truth pose; prints both statistics and their difference.

    python bench/bunny_inspect.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import DATA
from scanqc.registration import InspectConfig, inspect, load_mesh, load_points
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.transforms import read_stanford_conf


def main() -> int:
    d = DATA / "stanford_bunny"
    zipper = load_mesh(d / "reconstruction" / "bun_zipper.ply")
    poses = read_stanford_conf(str(d / "bun.conf"))
    cfg = InspectConfig(Tolerance.symmetric(0.0005), scan_units="m", cad_units="m")
    print(
        f"{'scan':9s} {'status':6s} {'mean ours mm':>12s} {'mean gt mm':>11s} {'diff mm':>8s} {'rms ours':>9s} "
        f"{'rms gt':>8s} {'time s':>7s}"
    )
    worst = 0.0
    for name in sorted(poses):
        scan = load_points(d / name)
        ours = inspect(scan, zipper, config=cfg)
        gt = inspect(scan, zipper, config=cfg, T_init=poses[name])
        diff = 1000 * (ours.stats.mean - gt.stats.mean)
        worst = max(worst, abs(diff))
        print(
            f"{name[:-4]:9s} {ours.status:6s} {1000 * ours.stats.mean:12.4f} {1000 * gt.stats.mean:11.4f} {diff:8.4f} "
            f"{1000 * ours.stats.rms:9.4f} {1000 * gt.stats.rms:8.4f} {ours.timings['total_s']:7.2f}",
            flush=True,
        )
    print(f"largest |mean difference|: {worst:.4f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
