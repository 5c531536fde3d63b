"""Write samples/scans/featuretype_scan.ply: a synthetic scan of the real CAD part
samples/cad/featuretype.STL (inches), ray-cast from four viewpoints at 0.03 in spacing, with
0.0008 in (0.02 mm) noise, two bumps and two dents of 0.01-0.02 in (0.25-0.5 mm), in a random
pose. Deterministic (seed 2026). The scan is what the README's inspection demo uses.

    python bench/make_demo_scan.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.synthetic import part_scan, raycast_scan  # noqa: E402
from scanqc.registration import PointCloud, load_mesh, save_points  # noqa: E402
from scanqc.registration.transforms import apply, make_transform, random_rotation  # noqa: E402


def main() -> int:
    cad = load_mesh(ROOT / "samples" / "cad" / "featuretype.STL")
    rng = np.random.default_rng(2026)
    top, _ = raycast_scan(cad, directions=[(-1, -0.6, -1.2)], spacing=0.05)
    c = top[rng.choice(len(top), 4, replace=False)]
    defects = [(c[0], 0.25, 0.02), (c[1], 0.2, -0.015), (c[2], 0.3, 0.012), (c[3], 0.15, -0.02)]
    P, _ = part_scan(cad, rng, spacing=0.03, noise=0.0008, defects=defects)
    M = make_transform(random_rotation(rng), rng.uniform(-2, 2, 3))
    out = ROOT / "samples" / "scans" / "featuretype_scan.ply"
    save_points(out, PointCloud(apply(M, P).astype(np.float32).astype(np.float64)))
    print(f"wrote {out}: {len(P)} points")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
