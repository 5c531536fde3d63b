"""ScanQC's least-squares fits against NIST's reference fits (the L2 reference pairs of NIST's Algorithm
Testing System, ASME B89.4.10): every data set in ../shared/data/nist_l2 (or $SCANQC_DATA/nist_l2, or
--dir), fitted by :func:`scanqc.registration.fit.shapes.fit_shape` and compared in NIST's conventions
(README there): location |p - p_ref| with a cylinder's or cone's point taken as the axis point nearest
the centroid, orientation 2 asin(|a - a_ref| / 2) (sign-free except a cone's), size |d - d_ref|, a cone's
apex angle. A pair passes when each difference is under 1e-9 of the data's extent (angles: 1e-9 rad).

    python bench/nist_l2.py [--dir DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.cases import DATA  # noqa: E402

KINDS = {
    "Line2d": "line",
    "Line3d": "line",
    "Plane": "plane",
    "Circle3d": "circle",
    "Sphere": "sphere",
    "Cylinder": "cylinder",
    "Cone": "cone",
}
REL = 1e-9  # of the data's extent (lengths) or in radians (angles)


def read_ds(path: Path) -> np.ndarray:
    lines = path.read_text().split("\n")
    n = int(lines[0])
    return np.array([[float(v) for v in ln.split()] for ln in lines[1 : n + 1]])


def read_fit(path: Path) -> list[float]:
    return [float(t) for t in path.read_text().split()]


def _angle(a, b, signed: bool = False) -> float:
    a, b = np.asarray(a, float) / np.linalg.norm(a), np.asarray(b, float) / np.linalg.norm(b)
    if not signed and a @ b < 0:
        a = -a
    return float(2 * np.arcsin(min(np.linalg.norm(a - b) / 2, 1.0)))


def compare(kind: str, P: np.ndarray, ref: list[float]) -> dict:
    """One pair: ScanQC's fit against NIST's, the differences and whether each is within REL."""
    from scanqc.registration.fit.shapes import fit_shape

    t0 = time.perf_counter()
    f = fit_shape(P, KINDS[kind])
    wall = time.perf_counter() - t0
    ext = float(np.linalg.norm(np.ptp(P, axis=0)))
    out = {"status": f.status, "n": len(P), "extent": ext, "seconds": wall}
    if not f.ok:
        return out | {"passed": False, "reason": f.reason}
    q = f.parameters
    p = q.get("center", q.get("point"))
    a = q.get("normal", q.get("direction"))
    out["location"] = float(np.linalg.norm(np.asarray(p) - ref[:3]))
    if a is not None:
        out["angle"] = _angle(a, ref[3:6], signed=kind == "Cone")
    if kind in ("Circle3d", "Cylinder"):
        out["size"] = abs(q["diameter"] - ref[6])
    elif kind == "Sphere":
        out["size"] = abs(q["diameter"] - ref[3])
    elif kind == "Cone":
        alpha = np.radians(q["apex_angle_deg"] / 2)
        out["size"] = abs(q["radius"] * np.cos(alpha) - ref[6])  # NIST's line 7: the orthogonal distance
        out["apex_angle"] = abs(np.radians(q["apex_angle_deg"]) - np.radians(ref[7]))
    lengths = [out[k] for k in ("location", "size") if k in out]
    angles = [out[k] for k in ("angle", "apex_angle") if k in out]
    out["passed"] = all(v <= REL * ext for v in lengths) and all(v <= REL for v in angles)
    return out


def run(folder: Path) -> list[dict]:
    rows = []
    for kind in KINDS:
        for ds in sorted((folder / kind).glob("*.ds"), key=lambda p: (len(p.stem), p.stem)):
            rows.append({"kind": kind, "set": ds.stem, **compare(kind, read_ds(ds), read_fit(ds.with_suffix(".fit")))})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dir", type=Path, default=DATA / "nist_l2")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = run(a.dir)
    if a.json:
        print(json.dumps(rows, indent=1))
        return 0 if all(r["passed"] for r in rows) else 1
    print(f"{'set':10s} {'n':>4s} {'extent':>9s} {'location':>9s} {'angle rad':>9s} {'size':>9s} {'apex rad':>9s} ok")
    f = lambda v: "-" if v is None else f"{v:9.1e}"  # noqa: E731
    for r in rows:
        print(
            f"{r['set']:10s} {r['n']:4d} {r['extent']:9.3g} {f(r.get('location'))} {f(r.get('angle'))} "
            f"{f(r.get('size'))} {f(r.get('apex_angle'))} {'yes' if r['passed'] else 'NO ' + r.get('reason', '')}"
        )
    worst = max(max(r.get("location", 0), r.get("size", 0)) / r["extent"] for r in rows)
    print(
        f"{sum(r['passed'] for r in rows)} of {len(rows)} pairs within {REL:g} of their extent; worst length "
        f"difference {worst:.2e} of the extent; {sum(r['seconds'] for r in rows):.2f} s in all"
    )
    return 0 if all(r["passed"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
