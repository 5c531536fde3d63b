"""Load test of the REST API: N clients submit inspections of the sample part at once to a real
`scanqc api` process on loopback, retry after a 429, and poll until their job ends. Checks that
every accepted job completes (done or failed with a reason) and is listed, none lost; prints
throughput and latency percentiles.

    python bench/api_load.py [--clients 20] [--jobs-per-client 1] [--deadline 900]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    import httpx

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--jobs-per-client", type=int, default=1)
    ap.add_argument("--deadline", type=float, default=900.0, help="seconds for the whole run")
    a = ap.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    data = tempfile.mkdtemp(prefix="scanqc-load-")
    exe = Path(sys.executable).with_name("scanqc")
    server = subprocess.Popen(
        [str(exe), "api", "--port", str(port), "--data-dir", data], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT
    )
    base = f"http://127.0.0.1:{port}"
    for _ in range(200):
        try:
            urllib.request.urlopen(f"{base}/api/health", timeout=2).read()
            break
        except OSError:
            time.sleep(0.2)
    scan = (ROOT / "samples" / "scans" / "featuretype_scan.ply").read_bytes()
    cad = (ROOT / "samples" / "cad" / "featuretype.STL").read_bytes()
    t_start = time.perf_counter()
    end = time.time() + a.deadline
    lock = threading.Lock()
    accepted, refused, finished, submit_ms, poll_errors = [], [], {}, [], []

    def client(k: int) -> None:
        with httpx.Client(base_url=base, timeout=60) as c:
            for _ in range(a.jobs_per_client):
                job_id, t0 = None, time.perf_counter()
                while job_id is None and time.time() < end:
                    ts = time.perf_counter()
                    r = c.post(
                        "/api/inspections",
                        files={"scan": ("scan.ply", scan), "cad": ("part.stl", cad)},
                        data={"tolerance": "0.004"},
                    )
                    with lock:
                        submit_ms.append(1000 * (time.perf_counter() - ts))
                    if r.status_code == 202:
                        job_id = r.json()["id"]
                        with lock:
                            accepted.append(job_id)
                    elif r.status_code == 429:
                        with lock:
                            refused.append(k)
                        time.sleep(2.0)
                    else:
                        raise RuntimeError(f"unexpected {r.status_code}: {r.text}")
                while job_id is not None and time.time() < end:
                    r = c.get(f"/api/inspections/{job_id}")
                    if r.status_code != 200:
                        with lock:
                            poll_errors.append(r.status_code)
                    elif r.json()["status"] in ("done", "failed"):
                        with lock:
                            finished[job_id] = (r.json()["status"], time.perf_counter() - t0)
                        break
                    time.sleep(0.5)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(a.clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t_start
    listed = httpx.get(f"{base}/api/inspections", params={"limit": 200}, timeout=60).json()
    server.terminate()
    server.wait(30)
    lat = np.array([v[1] for v in finished.values()])
    statuses = [v[0] for v in finished.values()]
    listed_ids = {j["id"] for j in listed["items"]}
    lost = [j for j in accepted if j not in finished or j not in listed_ids]
    print(
        f"clients {a.clients}, jobs asked {a.clients * a.jobs_per_client}, accepted {len(accepted)}, "
        f"429 answers {len(refused)} (then retried), finished {len(finished)} "
        f"({statuses.count('done')} done, {statuses.count('failed')} failed), lost {len(lost)}, poll errors "
        f"{len(poll_errors)}"
    )
    if len(lat):
        p50, p90, p99 = np.percentile(lat, [50, 90, 99])
        print(
            f"wall {wall:.1f} s, throughput {len(finished) / wall * 60:.1f} inspections/min; submit-to-done latency "
            f"p50 {p50:.1f} s, p90 {p90:.1f} s, p99 {p99:.1f} s, max {lat.max():.1f} s"
        )
        print(
            f"submit request latency p50 {np.percentile(submit_ms, 50):.0f} ms, p99 "
            f"{np.percentile(submit_ms, 99):.0f} ms"
        )
    if lost:
        raise SystemExit(f"lost jobs: {lost}")


if __name__ == "__main__":
    main()
