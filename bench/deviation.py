"""Deviation benchmark: ScanQC's signed point-to-mesh distance against CloudCompare's
cloud-to-mesh distance (C2M) on the same data, side by side in one run.

    python bench/deviation.py [--points 1000000] [--cad rocker-arm]

The CAD is a real part from ../shared/data/cad (rocker-arm: 20,088 triangles, scaled to 100 mm
tall); the scan is 1 M points ray-cast on it from four viewpoints, in scan-line order, with 0.02 mm
noise and a few 0.2-0.5 mm bumps and dents, already in the CAD frame (this measures the distance
computation, not the alignment).
CloudCompare runs headless (QT_QPA_PLATFORM=offscreen); its time is the sum of its own
[computeApproxDistances] and [ComputeDistances] lines (file loading excluded, as ours excludes it).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.cases import DATA
from scanqc.registration import Mesh, load_mesh
from scanqc.registration.inspection.deviation import Surface


def make_scan(cad: Mesh, n: int, seed: int = 0) -> np.ndarray:
    """About n points ray-cast from four viewpoints (scan-line order, as a scanner writes them),
    with a few 0.2-0.5 mm bumps and dents and 0.02 mm noise."""
    from bench.synthetic import add_defects, raycast_scan

    rng = np.random.default_rng(seed)
    dirs = [(-1, -0.6, -1.2), (1, -0.3, -1.0), (0.2, 1.0, -1.1), (-0.4, 0.2, 1.0)]
    probe, _ = raycast_scan(cad, directions=dirs, spacing=1.0)
    P, N = raycast_scan(cad, directions=dirs, spacing=float(np.sqrt(len(probe) / n)))
    P, N = P[:n], N[:n]
    defects = [
        (c, rng.uniform(2, 5), rng.choice([-1, 1]) * rng.uniform(0.2, 0.5))
        for c in P[rng.choice(len(P), 6, replace=False)]
    ]
    return add_defects(P, N, defects) + rng.normal(scale=0.02, size=P.shape)


def cloudcompare(scan: np.ndarray, cad: Mesh, work: Path) -> tuple[np.ndarray, float, float]:
    """(signed distances in input order, CloudCompare's distance time, its whole process time)."""
    import trimesh

    exe = shutil.which("CloudCompare") or shutil.which("cloudcompare")
    if exe is None:
        raise SystemExit("CloudCompare not found: apt-get install cloudcompare")
    np.savetxt(work / "scan.xyz", scan, fmt="%.8f")
    trimesh.Trimesh(cad.vertices, cad.faces, process=False).export(str(work / "cad.stl"))
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    t0 = time.perf_counter()
    p = subprocess.run(
        [
            exe,
            "-SILENT",
            "-AUTO_SAVE",
            "OFF",
            "-C_EXPORT_FMT",
            "ASC",
            "-PREC",
            "8",
            "-SEP",
            "SPACE",
            "-O",
            "scan.xyz",
            "-O",
            "cad.stl",
            "-C2M_DIST",
            "-SAVE_CLOUDS",
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    wall = time.perf_counter() - t0
    log = p.stdout + p.stderr
    times = [float(x) for x in re.findall(r"\[(?:computeApproxDistances|ComputeDistances)\] Time: ([0-9.]+) s", log)]
    out = sorted(work.glob("scan_C2M_DIST*.asc"))
    if p.returncode != 0 or not out or not times:
        raise SystemExit(f"CloudCompare failed:\n{log[-2000:]}")
    d = np.loadtxt(out[-1])[:, 3]
    return d, float(sum(times)), wall


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--cad", default="rocker-arm")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of each (best reported, all listed)")
    args = ap.parse_args()
    src = next((DATA / "cad").glob(f"{args.cad}.*"))
    raw = load_mesh(src)
    scale = 100.0 / float(np.ptp(raw.vertices[:, 2])) if args.cad == "rocker-arm" else 1.0
    cad = Mesh(raw.vertices * scale, raw.faces, src.name)
    scan = make_scan(cad, args.points)
    print(
        f"CAD {src.name}: {len(cad.faces)} triangles, {np.ptp(cad.vertices, axis=0).round(1)} mm; scan {len(scan)} "
        "points"
    )

    runs = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        surf = Surface(cad)
        t1 = time.perf_counter()
        f = surf.signed_distance(scan)
        t2 = time.perf_counter()
        runs.append((t2 - t0, t1 - t0, t2 - t1))
    ours = f.signed
    cc_runs = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            cc, cc_s, cc_wall = cloudcompare(scan, cad, Path(tmp))
        cc_runs.append((cc_s, cc_wall))
    cc_s, cc_wall = min(cc_runs)
    best = min(runs)
    diff = np.abs(ours - cc)
    print(
        f"ours:         {best[0]:.3f} s  (build {best[1]:.3f} s + query {best[2]:.3f} s; runs: "
        + ", ".join(f"{r[0]:.3f}" for r in runs)
        + ")"
    )
    print(
        f"CloudCompare: {cc_s:.3f} s  (its C2M timing lines; whole process incl. file I/O {cc_wall:.2f} s; runs: "
        + ", ".join(f"{r[0]:.3f}" for r in cc_runs)
        + ")"
    )
    print(f"ratio ours / CloudCompare: {best[0] / cc_s:.2f}")
    print(
        f"|ours - CloudCompare|: median {np.median(diff):.2e} mm, p95 {np.percentile(diff, 95):.2e} mm, "
        f"max {diff.max():.2e} mm; sign agreement {100 * np.mean(np.sign(ours) == np.sign(cc)):.3f}% "
        f"(|d| > 0.01 mm: {100 * np.mean((np.sign(ours) == np.sign(cc))[np.abs(cc) > 0.01]):.3f}%)"
    )
    print(f"mean ours {ours.mean():+.5f}  CloudCompare {cc.mean():+.5f}; std {ours.std():.5f} / {cc.std():.5f}")
    referee(scan, cad, ours, cc, diff)
    return 0


def _brute(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Exact unsigned distance of each point to the nearest of every triangle (our compiled closest-point on a
    triangle, Ericson's, over all of them: no grid, no pruning)."""
    from scanqc.registration.kernels.jit import nb
    from scanqc.registration.kernels.nearest import closest

    @nb.njit(parallel=True)
    def run(P, T):
        out = np.full(P.shape[0], np.inf)
        for i in nb.prange(P.shape[0]):
            for f in range(T.shape[0]):
                a, b, c = T[f, 0], T[f, 1], T[f, 2]
                qx, qy, qz, _, _, _ = closest(
                    P[i, 0], P[i, 1], P[i, 2], a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]
                )
                d = (qx - P[i, 0]) ** 2 + (qy - P[i, 1]) ** 2 + (qz - P[i, 2]) ** 2
                if d < out[i]:
                    out[i] = d
        return np.sqrt(out)

    return run(np.ascontiguousarray(points), np.ascontiguousarray(T))


def referee(scan: np.ndarray, cad: Mesh, ours: np.ndarray, cc: np.ndarray, diff: np.ndarray) -> None:
    """Where the two differ by more than 1e-4 mm: the exact unsigned distance by brute force, and whose it is."""
    far = np.flatnonzero(diff > 1e-4)
    if not len(far):
        return
    pick = far[:2000]
    exact = _brute(scan[pick], cad.vertices[cad.faces])
    e_ours, e_cc = np.abs(np.abs(ours[pick]) - exact), np.abs(np.abs(cc[pick]) - exact)
    print(
        f"{len(far)} points differ by > 1e-4 mm; on {len(pick)} of them the exact distance (brute force over every "
        f"triangle) is ours to {e_ours.max():.2e} mm and CloudCompare's to {e_cc.max():.2e} mm "
        f"(median {np.median(e_cc):.2e})"
    )


if __name__ == "__main__":
    raise SystemExit(main())
