"""Batches: N inspections of the featuretype part on the local engine (one after the other, in this
process) and on a local Ray cluster with two workers, side by side in one run.

    python bench/batch.py [--parts 40]

Each part is the real featuretype scan (52,787 points) against its STEP (features and GD&T on), no
report files (the same work both ways). Prints, per engine: wall time, throughput (parts a minute),
per-part latency (submission to result; median and max), and Ray's overhead on one machine: its
start-up and the difference between its total and the sum of its tasks' own times over two workers.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCAN = ROOT / "samples" / "scans" / "featuretype_scan.ply"
CAD = ROOT / "samples" / "cad" / "featuretype.STEP"


def jobs(n: int):
    from scanqc.app.production.engines import PartJob
    from scanqc.app.requests import InspectRequest

    req = InspectRequest(tolerance=0.01).model_dump()
    return [PartJob(k, str(SCAN), str(CAD), req, None, False) for k in range(n)]


def timed_part(job):
    """part_outcome with its own wall time (to separate Ray's overhead from the work)."""
    from scanqc.app.production.engines import part_outcome

    t0 = time.perf_counter()
    row = part_outcome(job)
    return row, time.perf_counter() - t0


def local(n: int) -> dict:
    t0 = time.perf_counter()
    lat, own = [], []
    for job in jobs(n):
        time.perf_counter()
        row, dt = timed_part(job)
        assert row["status"] == "ok", row
        own.append(dt)
        lat.append(time.perf_counter() - t0)  # all submitted at once: a part's latency is its finish time
    return {"wall": time.perf_counter() - t0, "latency": lat, "own": own, "startup": 0.0, "workers": 1}


def on_ray(n: int) -> dict:
    import ray

    t0 = time.perf_counter()
    ray.init(
        num_cpus=2,
        object_store_memory=100 * 2**20,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}},
    )
    startup = time.perf_counter() - t0
    task = ray.remote(num_cpus=1, max_retries=3)(timed_part)
    t1 = time.perf_counter()
    pending = [task.remote(j) for j in jobs(n)]
    lat, own = [], []
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        row, dt = ray.get(done[0])
        assert row["status"] == "ok", row
        own.append(dt)
        lat.append(time.perf_counter() - t1)
    wall = time.perf_counter() - t1
    workers = int(ray.cluster_resources().get("CPU", 0))
    ray.shutdown()
    return {"wall": wall, "latency": lat, "own": own, "startup": startup, "workers": workers}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", type=int, default=40)
    args = ap.parse_args()
    print(
        "| engine | parts | workers | wall s | parts / min | latency median s | latency max s | mean part s | "
        "start-up s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    res = {}
    for name, fn in (("local", local), ("ray (local cluster)", on_ray)):
        r = res[name] = fn(args.parts)
        print(
            f"| {name} | {args.parts} | {r['workers']} | {r['wall']:.1f} | {60 * args.parts / r['wall']:.1f} | "
            f"{statistics.median(r['latency']):.1f} | {max(r['latency']):.1f} | {statistics.mean(r['own']):.2f} | "
            f"{r['startup']:.1f} |",
            flush=True,
        )
    r = res["ray (local cluster)"]
    ideal = sum(r["own"]) / max(r["workers"], 1)
    print(
        f"\nRay's overhead on one machine: start-up {r['startup']:.1f} s; wall {r['wall']:.1f} s against {ideal:.1f} "
        "s of its "
        f"tasks' own time over {r['workers']} workers ({100 * (r['wall'] / ideal - 1):.0f} % more); a part alone takes "
        f"{statistics.mean(r['own']):.2f} s in a worker (1 thread) against {statistics.mean(res['local']['own']):.2f} "
        "s here "
        f"(2 threads)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
