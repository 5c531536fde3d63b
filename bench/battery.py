"""A battery of inspections where the truth is known: every CAD part, scans of several kinds, random poses.

    python bench/battery.py [--kinds 4views,1view,2views,noisy,strays] [--parts angle_block.STL,...] [--poses 3]

Each part (the meshes and STEP parts of ../shared/data/cad, or $SCANQC_DATA/cad; meshes scaled to a
150 mm diagonal, STEP parts in their own units) is ray-cast from one, two or four directions (about
150,000 points), given four bumps and dents of 2-5 mm radius and 0.2-0.5 mm height, noise (0.02 mm, or
0.08 mm for ``noisy``) and, for ``strays``, 3 % more points scattered in the air around it (all scaled
with the part: a 150 mm part gets these figures). Then a random rigid pose, and ScanQC's ``inspect``
(global alignment, best fit, symmetric twins, deviations, GD&T) with the scan's units stated.

Each run is one of: right (``ok`` within 0.05 deg and 1e-3 of the diagonal at the part's centre),
refused and right anyway, refused, wrong but said doubtful (``ok``, and the reason says the best pose found
still leaves much of the scan off the surface: check it or give ``--init``), or **confidently wrong** (``ok``,
not right, nothing said: the one outcome that must never happen). A symmetric part (plate_holes) is expected
to be refused as ambiguous.
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import DATA
from bench.synthetic import add_defects, raycast_scan

PARTS = (
    "angle_block.STL",
    "fandisk.obj",
    "featuretype.STEP",
    "idler_riser.STL",
    "plate_holes.STL",
    "rocker-arm.obj",
    "nist_pmi/nist_ctc_01_asme1_ap242.stp",
    "nist_pmi/nist_ctc_02_asme1_ap242.stp",
    "nist_pmi/nist_ctc_03_asme1_ap242.stp",
)
VIEWS = [(-1, -0.6, -1.2), (1, -0.3, -1.0), (0.2, 1.0, -1.1), (-0.4, 0.2, 1.0)]
KINDS = {
    "4views": (VIEWS, 0.02, 0.0),
    "1view": (VIEWS[:1], 0.02, 0.0),
    "2views": (VIEWS[:2], 0.02, 0.0),
    "noisy": (VIEWS, 0.08, 0.0),
    "strays": (VIEWS, 0.02, 0.03),
}


def part(name: str):
    from scanqc.registration import load_mesh

    mesh = load_mesh(DATA / "cad" / name)
    if mesh.brep is not None:
        return mesh
    return replace(mesh, vertices=mesh.vertices * 150.0 / float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))))


def scan(mesh, kind: str, rng) -> np.ndarray:
    views, noise, strays = KINDS[kind]
    u = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) / 150.0  # the part's scale: figures are for 150 mm
    probe, _ = raycast_scan(mesh, directions=views, spacing=150 * u / 300)
    P, N = raycast_scan(mesh, directions=views, spacing=150 * u / 300 * np.sqrt(len(probe) / 150_000))
    defects = [
        (c, u * rng.uniform(2, 5), u * rng.choice([-1, 1]) * rng.uniform(0.2, 0.5))
        for c in P[rng.choice(len(P), 4, replace=False)]
    ]
    P = add_defects(P, N, defects) + rng.normal(scale=noise * u, size=P.shape)
    if strays:
        lo, hi = P.min(0), P.max(0)
        P = np.vstack([P, rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (int(strays * len(P)), 3))])
    return P


def outcome(r, M, mesh) -> tuple[str, float, float]:
    """(outcome, rotation error deg, translation error at the part's centre) of result r for the pose M."""
    E = r.T_cad_scan @ M  # CAD -> CAD: the identity when right
    c = mesh.vertices.mean(0)
    rot = float(np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1))))
    tr = float(np.linalg.norm(E[:3, :3] @ c + E[:3, 3] - c))
    right = rot < 0.05 and tr < 1e-3 * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    if r.status == "ok":
        return (
            ("right" if right else "wrong, said doubtful" if r.symmetry.still_doubtful else "CONFIDENTLY WRONG"),
            rot,
            tr,
        )
    return ("refused, right anyway" if right else "refused"), rot, tr


def main() -> int:
    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance
    from scanqc.registration.transforms import apply, make_transform, random_rotation

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--poses", type=int, default=3)
    args = ap.parse_args()
    counts: Counter = Counter()
    for name in args.parts.split(","):
        mesh = part(name)
        u = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0))) / 150.0
        for kind in args.kinds.split(","):
            rng = np.random.default_rng(zlib.crc32(f"{name}/{kind}".encode()))
            P = scan(mesh, kind, rng)
            for k in range(args.poses):
                M = make_transform(random_rotation(rng), rng.uniform(-300, 300, 3) * u)
                t0 = time.perf_counter()
                r = inspect(
                    apply(M, P),
                    mesh,
                    config=InspectConfig(Tolerance.symmetric(0.1 * u), scan_units=mesh.units or "mm"),
                    seed=k,
                )
                what, rot, tr = outcome(r, M, mesh)
                counts[what] += 1
                print(
                    f"{name:38s} {kind:7s} pose {k}: {what:22s} {rot:8.4f} deg {tr:9.4f} at the centre "
                    f"{time.perf_counter() - t0:5.1f} s  {'' if r.status == 'ok' else r.reason[:110]}",
                    flush=True,
                )
    print("\n" + ", ".join(f"{v} {k}" for k, v in counts.most_common()))
    return 1 if counts["CONFIDENTLY WRONG"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
