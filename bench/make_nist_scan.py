"""Write samples/scans/nist_ctc_01_scan.ply: a simulated scan of the NIST CTC-01 part
(samples/cad/nist_pmi/nist_ctc_01_asme1_ap242.stp, mm) with two defects, for the GD&T demo.

No physical scan of the NIST parts exists. This one is made by our scanner simulation
(tests/partscan.py): 60,000 points spread over the whole part as a full-coverage structured-light
scan would give (the part turned on a table), put exactly on each face's nominal surface, then
two known errors and 0.005 mm noise, then a rigid motion the inspection has to find:

- the largest bore (faces 90 and 91) enlarged by 0.04 mm in diameter;
- the largest plane bumped 0.05 mm at its centre (a dent in reverse: excess material).

Deterministic (seed 2026).

    python bench/make_nist_scan.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from scanqc.registration import PointCloud, load_mesh, save_points  # noqa: E402
from scanqc.registration.transforms import apply, make_transform  # noqa: E402

CAD = ROOT / "samples" / "cad" / "nist_pmi" / "nist_ctc_01_asme1_ap242.stp"
OUT = ROOT / "samples" / "scans" / "nist_ctc_01_scan.ply"


def main() -> int:
    from partscan import sample

    mesh = load_mesh(CAD)
    planes = sorted((f for f in mesh.brep.faces if f.kind == "plane"), key=lambda f: -f.area)
    big = planes[0]
    errors = {"enlarge": [((91, 90), 0.04)], "bump": [(big.index, 0.05, 0.1 * np.sqrt(big.area))]}
    P, _ = sample(mesh, 60_000, noise=0.005, errors=errors, seed=2026)
    c = np.cos(np.radians(20.0)), np.sin(np.radians(20.0))
    R = np.array([[c[0], -c[1], 0], [c[1], c[0], 0], [0, 0, 1.0]])
    M = make_transform(R, np.array([40.0, -15.0, 8.0]))
    save_points(OUT, PointCloud(apply(M, P).astype(np.float32).astype(np.float64)))
    print(f"wrote {OUT}: {len(P)} points (bump on face {big.index})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
