"""Side-by-side benchmark: ScanQC's `align` (no options) against Open3D's documented pipeline
(given a well-chosen voxel per data set), on the real pairs with random initial poses.

    python bench/align.py [--trials 3] [--families bunny,lidar,3dmatch,negative] [--json out.json]
                          [--global ransac|fgr|certified] [--method point_to_plane|...] [--reference ransac|fgr]
                          [--repeat K]

A case succeeds when the pose is within its tolerance (bunny 2 deg / 2 mm, 3DMatch 15 deg /
30 cm, LiDAR 0.5 deg / 10 cm); for ScanQC it must also say `ok`. Negative cases (no true pose)
succeed when ScanQC says `failed`; for the reference, which has no way to say so, they are
listed but not scored. Prints counts, confident-wrong answers and the time ratio ours/reference.

With ``--repeat K`` each case runs K times on both sides, in alternating order, and each side's time is its
fastest of the K (the first run's poses are the ones scored): on a shared machine, whose speed drifts by
tens of percent within minutes, this is the steadier ratio.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import bunny_cases, lidar_cases, negative_cases, threedmatch_cases
from bench.reference import open3d_reference
from scanqc.registration import AlignConfig, align
from scanqc.registration.config import GLOBALS, METHODS
from scanqc.registration.transforms import pose_error

FAMILIES = {"bunny": bunny_cases, "lidar": lidar_cases, "3dmatch": threedmatch_cases, "negative": negative_cases}


def run_case(c, config: AlignConfig, reference: str, repeat: int, first: str) -> dict:
    """One case, both sides ``repeat`` times in alternating order (starting with ``first``): the first run's
    poses, each side's fastest time."""
    t_ours = t_ref = float("inf")
    r = T_ref = None
    for k in range(max(1, repeat)):
        for side in ("ours", "ref") if (k % 2 == 0) == (first == "ours") else ("ref", "ours"):
            if side == "ours":
                t0 = time.perf_counter()
                out = align(c.source, c.target, seed=0, config=config)
                t_ours = min(t_ours, time.perf_counter() - t0)
                r = r or out
            else:
                T, _, t = open3d_reference(c.source, c.target, c.ref_voxel, global_method=reference)
                t_ref = min(t_ref, t)
                T_ref = T if T_ref is None else T_ref
    if c.T_gt is None:
        ours_ok, ref_ok = r.status == "failed", None
        e_ours = e_ref = (float("nan"), float("nan"))
    else:
        e_ours, e_ref = pose_error(r.T_target_source, c.T_gt), pose_error(T_ref, c.T_gt)
        within = lambda e: e[0] < c.rot_tol_deg and e[1] < c.trans_tol  # noqa: E731
        ours_ok, ref_ok = r.status == "ok" and within(e_ours), within(e_ref)
    return {
        "case": c.label,
        "family": c.family,
        "ours_status": r.status,
        "ours_success": ours_ok,
        "ours_rot_deg": e_ours[0],
        "ours_trans": e_ours[1],
        "ours_s": t_ours,
        "ref_success": ref_ok,
        "ref_rot_deg": e_ref[0],
        "ref_trans": e_ref[1],
        "ref_s": t_ref,
        "confident_wrong": c.T_gt is not None
        and r.status == "ok"
        and not ours_ok
        or (c.T_gt is None and r.status == "ok"),
        "reason": r.reason,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3, help="random initial poses per case")
    ap.add_argument("--families", default="bunny,lidar,3dmatch,negative")
    ap.add_argument("--json", type=Path, help="write per-case rows here")
    ap.add_argument(
        "--global",
        dest="global_method",
        default="ransac",
        choices=GLOBALS,
        help="ScanQC's global stage (the reference is always Open3D's FPFH + RANSAC)",
    )
    ap.add_argument("--method", default="point_to_plane", choices=METHODS, help="ScanQC's ICP objective")
    ap.add_argument(
        "--reference",
        default="ransac",
        choices=("ransac", "fgr"),
        help="Open3D's pipeline: FPFH + RANSAC (default) or FPFH + FGR, then ICP",
    )
    ap.add_argument(
        "--repeat", type=int, default=1, help="runs per case and side, alternating; each side's fastest counts"
    )
    args = ap.parse_args()
    config = AlignConfig(global_method=args.global_method, method=args.method)

    rows = []
    align(
        *[
            c
            for c in (lambda c: (c.source[:5000], c.target[:5000]))(
                bunny_cases(1, sources=("bun045",), variants=("clean",))[0]
            )
        ]
    )  # warm-up imports
    for fam in args.families.split(","):
        for k, c in enumerate(FAMILIES[fam](args.trials if fam != "negative" else max(1, args.trials))):
            row = run_case(c, config, args.reference, args.repeat, first="ours" if k % 2 == 0 else "ref")
            rows.append(row)
            print(
                f"{c.label:42s} ours {row['ours_status']:6s} {'OK ' if row['ours_success'] else 'BAD'} "
                f"{row['ours_rot_deg']:7.3f} deg "
                f"{row['ours_trans']:9.5f} {row['ours_s']:6.2f}s | ref "
                f"{'OK ' if row['ref_success'] else ('-- ' if row['ref_success'] is None else 'BAD')} "
                f"{row['ref_rot_deg']:7.3f} deg "
                f"{row['ref_trans']:9.5f} {row['ref_s']:6.2f}s",
                flush=True,
            )
    print()
    by = defaultdict(list)
    for row in rows:
        by[row["family"]].append(row)
    tot_o = tot_r = 0.0
    print(
        f"{'family':10s} {'cases':>5s} {'ours ok':>8s} {'ref ok':>7s} {'conf.wrong':>10s} {'ours s':>8s} "
        f"{'ref s':>8s} {'ratio':>6s}"
    )
    for fam, rs in by.items():
        so, sr = sum(r["ours_s"] for r in rs), sum(r["ref_s"] for r in rs)
        tot_o, tot_r = tot_o + so, tot_r + sr
        ref_ok = "-" if fam == "negative" else str(sum(bool(r["ref_success"]) for r in rs))
        print(
            f"{fam:10s} {len(rs):5d} {sum(r['ours_success'] for r in rs):8d} {ref_ok:>7s} "
            f"{sum(r['confident_wrong'] for r in rs):10d} {so:8.2f} {sr:8.2f} {so / sr:6.2f}"
        )
    print(f"{'total':10s} {len(rows):5d} {'':8s} {'':7s} {'':10s} {tot_o:8.2f} {tot_r:8.2f} {tot_o / tot_r:6.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
