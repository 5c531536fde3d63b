"""LiDAR odometry beside KISS-ICP, in one run on the same frames: simulated closed loops with an exact ground
truth (bench/simulate_lidar.py: an uneven road and a perfectly flat one; ``skewed``: the uneven road with the
sensor moving during each sweep, PLY frames with a time a point, each side run with and without its deskewing),
ATE, KITTI relative errors, the loop's end error and frames a second. KISS-ICP runs in its own environment
(.refenv: `bash bench/setup_refs.sh`) with our max range and its own defaults (voxel max_range / 100; deskewing
only where the frames carry point times).

    .venv/bin/python bench/odometry.py [--frames 500] [--scenes uneven,flat,skewed,pair]"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
REFENV = ROOT / ".refenv" / "bin" / "python"
MAX_RANGE = 80.0


def ours(frames_dir: Path, deskew: bool = True) -> tuple[np.ndarray, float, dict]:
    from scanqc.registration.sequence.frames import frames, list_frames
    from scanqc.registration.sequence.odometry import OdometryConfig, odometry

    files = list_frames(frames_dir)
    loaded = list(frames(files, {}))  # read before the clock starts, as KISS-ICP's side does
    t0 = time.perf_counter()
    r = odometry(loaded, config=OdometryConfig(max_range=MAX_RANGE, deskew=deskew))
    return r.poses, time.perf_counter() - t0, r.flagged


def kiss(frames_dir: Path, out: Path, deskew: bool = False) -> tuple[np.ndarray | None, float]:
    if not REFENV.exists():
        return None, float("nan")
    from scanqc.registration.sequence.trajectory import read_kitti

    cmd = [str(REFENV), str(ROOT / "bench" / "_kiss_icp_run.py"), str(frames_dir), str(out)]
    cmd += ["--max-range", str(MAX_RANGE)] + (["--deskew"] if deskew else [])
    p = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return read_kitti(out), json.loads(p.stdout.splitlines()[-1])["seconds"]


def row(name: str, est: np.ndarray, gt: np.ndarray, seconds: float) -> dict:
    from scanqc.registration.sequence.trajectory import trajectory_error

    e = trajectory_error(est, gt)
    return {
        "method": name,
        "ate_m": round(e.ate_rmse, 4),
        "translation_pct": round(e.translation_pct, 4),
        "rotation_deg_per_m": round(e.rotation_deg_per_m, 5),
        "loop_end_m": round(float(np.linalg.norm(est[-1][:3, 3] - gt[-1][:3, 3])), 4),
        "fps": round(len(est) / seconds, 2),
    }


def lidar_pair() -> None:
    """The real small_gicp LiDAR pair (shared/data/registration_pairs/lidar_small_gicp) as a two-frame sequence
    (target, then source): frame 1's pose against the repository's T_target_source."""
    from scanqc.registration import load_points
    from scanqc.registration.transforms import pose_error

    src = ROOT.parent / "shared" / "data" / "registration_pairs" / "lidar_small_gicp"
    truth = np.loadtxt(src / "T_target_source.txt")
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "frames").mkdir()
        for k, name in enumerate(("target.ply", "source.ply")):
            P = load_points(src / name).points
            np.c_[P, np.ones(len(P))].astype(np.float32).tofile(Path(d) / "frames" / f"{k:06d}.bin")
        est, secs, flagged = ours(Path(d) / "frames")
        rot, trans = pose_error(est[1], truth)
        print(
            json.dumps(
                {"scene": "small_gicp pair", "method": "ScanQC", "rot_deg": round(rot, 3), "trans_m": round(trans, 4)}
            )
        )
        k, _ = kiss(Path(d) / "frames", Path(d) / "kiss.txt")
        if k is not None:
            rot, trans = pose_error(k[1], truth)
            print(
                json.dumps(
                    {
                        "scene": "small_gicp pair",
                        "method": "KISS-ICP",
                        "rot_deg": round(rot, 3),
                        "trans_m": round(trans, 4),
                    }
                )
            )


def main() -> None:
    from bench.simulate_lidar import simulate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--scenes", default="uneven,flat,pair")
    a = ap.parse_args()
    for scene in a.scenes.split(","):
        if scene == "pair":
            lidar_pair()
            continue
        with tempfile.TemporaryDirectory() as d:
            skew = scene == "skewed"
            gt = simulate(Path(d), frames=a.frames, flat=scene == "flat", skew=skew)
            path = float(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum())
            for deskew in (True, False) if skew else (False,):
                label = f"deskew {'on' if deskew else 'off'}" if skew else ""
                est, secs, flagged = ours(Path(d) / "frames", deskew=deskew)
                head = {"scene": scene, "frames": a.frames, "path_m": round(path, 1)} | (
                    {"run": label} if label else {}
                )
                print(json.dumps(head | row("ScanQC", est, gt, secs) | {"flagged": len(flagged)}), flush=True)
                k, ksecs = kiss(Path(d) / "frames", Path(d) / "kiss.txt", deskew=deskew)
                if k is not None:
                    print(json.dumps(head | row("KISS-ICP", k, gt, ksecs)), flush=True)


if __name__ == "__main__":
    main()
