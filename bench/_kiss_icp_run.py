"""Run KISS-ICP in its own environment (.refenv: `bash bench/setup_refs.sh`) on a folder of KITTI .bin frames:
writes the poses (KITTI) and the seconds it took (registration only, frames read before the clock starts).

    .refenv/bin/python bench/_kiss_icp_run.py FRAMES_DIR OUT.txt --max-range 80 [--threads 2]"""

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
a = ap.parse_args()
files = sorted(a.frames.glob("*.bin"))
frames = [np.fromfile(f, np.float32).reshape(-1, 4)[:, :3].astype(np.float64) for f in files]
cfg = KISSConfig()
cfg.data.max_range, cfg.data.min_range, cfg.data.deskew = a.max_range, a.min_range, False
cfg.registration.max_num_threads = a.threads
cfg.mapping.voxel_size = a.max_range / 100.0  # (its load_config default)
odo = KissICP(cfg)
poses = []
t0 = time.perf_counter()
for P in frames:
    odo.register_frame(P, np.zeros(len(P)))
    poses.append(np.asarray(odo.last_pose).copy())
secs = time.perf_counter() - t0
np.savetxt(a.out, np.asarray(poses)[:, :3, :].reshape(len(poses), 12), fmt="%.9e")
print(json.dumps({"seconds": secs, "frames": len(frames)}))
