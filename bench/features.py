"""Feature-inspection accuracy and cost on synthetic scans of the NIST CTC parts.

    python bench/features.py [--points 600000] [--parts 1 2 3]

Each part (STEP AP242 from ../shared/data/cad/nist_pmi, else samples/) is scanned synthetically
(tests/partscan.py: points on the exact surfaces, 0.002 mm noise, then a rigid motion) with four
known errors put into chosen faces: the largest bore enlarged by 0.04 mm, the second bore moved
sideways 0.03 mm, the largest plane bumped 0.05 mm, the second plane tilted 1 mrad. ScanQC's
``inspect`` (best fit, deviations, features, GD&T) measures them; untouched features should read
nominal. The cost of the features is their share of the same run's time (``features_s`` against
the rest of the inspection).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from bench.cases import DATA  # noqa: E402


def _part(n: int) -> Path:
    for base in (DATA / "cad" / "nist_pmi", ROOT / "samples" / "cad" / "nist_pmi"):
        p = base / f"nist_ctc_0{n}_asme1_ap242.stp"
        if p.exists():
            return p
    raise SystemExit(f"CTC-0{n} not found")


def _choose(mesh):
    from scanqc.registration.gdt.features import group_faces, nominal_of

    groups = group_faces(mesh.brep, mesh)
    area = {g: sum(mesh.brep.face(i).area for i in g) for g in groups}
    cyl = sorted((g for g in groups if mesh.brep.face(g[0]).kind == "cylinder"), key=lambda g: -area[g])
    pla = sorted((g for g in groups if mesh.brep.face(g[0]).kind == "plane"), key=lambda g: -area[g])
    return cyl[0], cyl[1], pla[0], pla[1], {g: nominal_of(mesh.brep, mesh, g) for g in groups}


def run(n: int, points: int) -> list[str]:
    from partscan import sample

    from scanqc.registration import InspectConfig, inspect, load_mesh
    from scanqc.registration.inspection.statistics import Tolerance

    mesh = load_mesh(_part(n))
    big, moved, flat, tilted, _ = _choose(mesh)
    axis = np.asarray(mesh.brep.face(moved[0]).params["axis_dir"], float)
    side = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    side /= np.linalg.norm(side)
    P, _ = sample(
        mesh,
        points,
        seed=n,
        errors={
            "enlarge": [(big, 0.04)],
            "move": [(moved, 0.03 * side)],
            "bump": [(flat[0], 0.05, 0.1 * np.sqrt(mesh.brep.face(flat[0]).area))],
            "tilt": [(tilted[0], 1e-3)],
        },
    )
    R = np.array([[np.cos(0.01), -np.sin(0.01), 0], [np.sin(0.01), np.cos(0.01), 0], [0, 0, 1.0]])
    t0 = time.perf_counter()
    r = inspect(
        P @ R.T + [0.5, -0.3, 0.2], mesh, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"), seed=0
    )
    wall = time.perf_counter() - t0
    by_face = {fc: f for f in r.to_dict()["features"] for fc in f["faces"]}
    fb, fm, ff, ft = by_face[big[0]], by_face[moved[0]], by_face[flat[0]], by_face[tilted[0]]
    untouched = [
        f
        for f in r.to_dict()["features"]
        if f["measured"] and f["type"] == "cylinder" and f["faces"][0] not in (big[0], moved[0])
    ]
    worst_d = max((abs(f["deviation"]["size"]) for f in untouched), default=float("nan"))
    worst_l = max((abs(f["deviation"]["location"]) for f in untouched), default=float("nan"))
    # in units of each value's own standard uncertainty: a short arc's size is poorly determined, and says so
    k = [
        max(
            abs(f["deviation"]["size"]) / f["uncertainty"]["diameter"],
            abs(f["deviation"]["location"]) / f["uncertainty"]["location"],
        )
        for f in untouched
    ]
    worst_k, beyond = max(k, default=float("nan")), sum(x > 2 for x in k)
    full = [f for f, x in zip(untouched, k) if f["uncertainty"]["diameter"] < 0.002]  # well-determined bores
    worst_full = max((abs(f["deviation"]["size"]) for f in full), default=float("nan"))
    tilt_len = np.sqrt(mesh.brep.face(tilted[0]).area)
    rows = [
        f"| CTC-0{n} | bore {fb['id']} enlarged 0.04 | d {fb['nominal']['diameter'] + 0.04:.4f} | "
        f"{fb['measured']['diameter']:.4f} | "
        f"{abs(fb['measured']['diameter'] - fb['nominal']['diameter'] - 0.04):.4f} |",
        f"| CTC-0{n} | bore {fm['id']} moved 0.03 | 0.0300 | {fm['deviation']['location']:.4f} | "
        f"{abs(fm['deviation']['location'] - 0.03):.4f} |",
        f"| CTC-0{n} | plane {ff['id']} bumped 0.05 | flatness 0.05 + noise | {ff['measured']['flatness']:.4f} | "
        f"{ff['measured']['flatness'] - 0.05:+.4f} (16-point low-pass, the default) |",
        f"| CTC-0{n} | plane {ft['id']} tilted 1 mrad | {np.degrees(1e-3):.4f} deg | "
        f"{ft['deviation']['angle_deg']:.4f} deg | "
        f"{abs(ft['deviation']['angle_deg'] - np.degrees(1e-3)):.4f} deg (face ~{tilt_len:.0f} mm) |",
        f"| CTC-0{n} | {len(untouched)} untouched bores | size 0, location 0 | worst {worst_d:.4f}, {worst_l:.4f} | "
        f"{max(worst_d, worst_l):.4f}; "
        f"worst {worst_k:.1f} u, {beyond} beyond 2 u; the {len(full)} with u(d) < 0.002: worst size {worst_full:.4f} |",
    ]
    t = r.timings
    cost = (
        f"| CTC-0{n} | {points:,} | {wall:.1f} | {t['features_s']:.1f} | "
        f"{t['features_s'] / max(wall - t['features_s'], 1e-9):.2f} | {len(r.to_dict()['gdt'])} |"
    )
    return rows, cost


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=600_000)
    ap.add_argument("--parts", type=int, nargs="+", default=[1, 2, 3])
    a = ap.parse_args()
    acc, cost = [], []
    for n in a.parts:
        rows, c = run(n, a.points)
        acc += rows
        cost.append(c)
    print("| part | error put in | truth | measured | error |\n|---|---|---|---|---|")
    print("\n".join(acc))
    print(
        "\n| part | points | inspect wall s | features + GD&T s | features / rest | GD&T items "
        "|\n|---|---|---|---|---|---|"
    )
    print("\n".join(cost))


if __name__ == "__main__":
    main()
