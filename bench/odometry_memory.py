"""Does a long LiDAR run hold more than a short one? The simulated loop (bench/simulate_lidar.py, 500 frames)
driven once and then several laps in a row (the frames read one at a time from disk, as the CLI does), each run
in a fresh child process: its peak memory, with no output map (``map_every=0``: what the odometry itself holds,
which should not grow with the sequence) and with the default map (every fifth frame, which does).

    .venv/bin/python bench/odometry_memory.py [--frames 500] [--laps 1,4]"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def child(frames_dir: Path, laps: int, map_every: int) -> None:
    from scanqc.registration.sequence.frames import frames, list_frames
    from scanqc.registration.sequence.odometry import OdometryConfig, odometry

    files = list_frames(frames_dir) * laps
    t0 = time.perf_counter()
    r = odometry(frames(files, {}), config=OdometryConfig(max_range=80.0, map_every=map_every))
    out = {"frames": len(r.poses), "laps": laps, "map_every": map_every, "seconds": round(time.perf_counter() - t0, 1)}
    out |= {"keyframes": len(r.keyframes), "loops": len(r.loop_closures), "map_points": len(r.map_points)}
    from bench._peak import own_peak_mb

    out["peak_mb"] = round(own_peak_mb(), 1)
    print(json.dumps(out), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--laps", default="1,4")
    ap.add_argument("--child", nargs=3, metavar=("DIR", "LAPS", "MAP_EVERY"))
    a = ap.parse_args()
    if a.child:
        return child(Path(a.child[0]), int(a.child[1]), int(a.child[2]))
    from bench.simulate_lidar import simulate

    with tempfile.TemporaryDirectory() as d:
        simulate(Path(d), frames=a.frames)
        for laps in (int(x) for x in a.laps.split(",")):
            for map_every in (0, 5):
                cmd = [sys.executable, __file__, "--child", str(Path(d) / "frames"), str(laps), str(map_every)]
                print(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
