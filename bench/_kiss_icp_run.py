"""Run KISS-ICP in its own environment (.refenv: `bash bench/setup_refs.sh`) on a folder of KITTI .bin frames
or of the simulator's binary PLYs (x y z intensity t, float32): writes the poses (KITTI) and the seconds it took
(registration only, frames read before the clock starts). ``--deskew``: its deskewing on, from the PLYs' t.

    .refenv/bin/python bench/_kiss_icp_run.py FRAMES_DIR OUT.txt --max-range 80 [--threads 2] [--deskew]"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
from kiss_icp.config import KISSConfig
from kiss_icp.kiss_icp import KissICP

ap = argparse.ArgumentParser()
ap.add_argument("frames", type=Path)
ap.add_argument("out", type=Path)
ap.add_argument("--max-range", type=float, default=100.0)
ap.add_argument("--min-range", type=float, default=1.0)
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--deskew", action="store_true")
a = ap.parse_args()


def read_ply(path: Path) -> np.ndarray:
    """The simulator's binary PLY: its header, then float32 rows of x y z intensity t."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    return np.frombuffer(raw[end:], "<f4").reshape(-1, 5)


files = sorted(a.frames.glob("*.bin")) or sorted(a.frames.glob("*.ply"))
rows = [np.fromfile(f, np.float32).reshape(-1, 4) if f.suffix == ".bin" else read_ply(f) for f in files]
frames = [r[:, :3].astype(np.float64) for r in rows]
times = [r[:, 4].astype(np.float64) if r.shape[1] > 4 and a.deskew else np.zeros(len(r)) for r in rows]
cfg = KISSConfig()
cfg.data.max_range, cfg.data.min_range, cfg.data.deskew = a.max_range, a.min_range, a.deskew
cfg.registration.max_num_threads = a.threads
cfg.mapping.voxel_size = a.max_range / 100.0  # (its load_config default)
odo = KissICP(cfg)
poses = []
t0 = time.perf_counter()
for P, t in zip(frames, times):
    odo.register_frame(P, t)
    poses.append(np.asarray(odo.last_pose).copy())
secs = time.perf_counter() - t0
np.savetxt(a.out, np.asarray(poses)[:, :3, :].reshape(len(poses), 12), fmt="%.9e")
print(json.dumps({"seconds": secs, "frames": len(frames)}))
