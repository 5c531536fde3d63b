"""Inspection accuracy on synthetic scans of every real CAD part in ../shared/data/cad.

For each part (scaled so its largest side is 150 mm): a scan ray-cast from four viewpoints,
0.02 mm noise, two bumps and two dents of 0.3-0.5 mm, in a random pose; inspected with
+/-0.1 mm. Prints |ours - exact| (median, p95), the share of defect points (|exact| > 0.15 mm)
flagged out of tolerance, the share of nominal points (|exact| < 0.05 mm) wrongly flagged, and the
verdicts of the clean and the defective scan.

    python bench/inspect_synthetic.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import DATA
from bench.synthetic import part_scan, raycast_scan
from scanqc.registration import InspectConfig, Mesh, inspect, load_mesh
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.transforms import apply, make_transform, random_rotation


def main() -> int:
    tol = 0.1
    print(
        f"{'part':18s} {'points':>7s} {'status':6s} {'med err':>8s} {'p95 err':>8s} {'defect hit':>10s} {'false':>7s} "
        f"{'clean':>6s} {'defect':>6s} {'time s':>6s}"
    )
    for f in sorted((DATA / "cad").iterdir()):
        if f.suffix.lower() not in (".stl", ".obj"):
            continue
        raw = load_mesh(f)
        cad = Mesh(raw.vertices * (150.0 / float(np.ptp(raw.vertices, axis=0).max())), raw.faces, f.name)
        rng = np.random.default_rng(11)
        top, _ = raycast_scan(cad, directions=[(-1, -0.6, -1.2)], spacing=1.0)
        c = top[rng.choice(len(top), 4, replace=False)]
        defects = [(c[0], 10.0, 0.5), (c[1], 8.0, -0.4), (c[2], 10.0, 0.3), (c[3], 8.0, -0.5)]
        surf = Surface(cad)
        row = {}
        for label, df in (("clean", ()), ("defective", defects)):
            P, _ = part_scan(cad, rng, spacing=0.5, noise=0.02, defects=df)
            truth = surf.signed_distance(P).signed
            M = make_transform(random_rotation(rng), rng.uniform(-50, 50, 3))
            t0 = time.perf_counter()
            r = inspect(
                apply(M, P), cad, config=InspectConfig(Tolerance.symmetric(tol), scan_units="mm", cad_units="mm")
            )
            dt = time.perf_counter() - t0
            row[label] = (r, truth, dt, len(P))
        r, truth, dt, n = row["defective"]
        if r.status != "ok":
            print(f"{f.name:18s} {n:7d} {r.status:6s} {r.reason[:80]}")
            continue
        err = np.abs(r.deviations - truth)
        flag = (r.deviations > tol) | (r.deviations < -tol)
        hit = flag[np.abs(truth) > 1.5 * tol].mean()
        false = flag[np.abs(truth) < 0.5 * tol].mean()
        print(
            f"{f.name:18s} {n:7d} {r.status:6s} {np.median(err):8.5f} {np.percentile(err, 95):8.5f} {100 * hit:9.1f}% "
            f"{100 * false:6.2f}% {row['clean'][0].verdict or row['clean'][0].status:>6s} {r.verdict:>6s} {dt:6.1f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
