"""Scan-to-scan comparison beside the references, in one run, on the same clouds, core points and parameters:
our C2C beside CloudCompare's -C2C_DIST, our M3C2 beside py4dgeo's (CloudCompare's algorithm as a library, in
its own environment: `bash bench/setup_refs.sh` makes .refenv), printing the agreement and the time ratios.

    .venv/bin/python bench/compare.py [--cases bunny,terrain-1m,terrain-10m] [--threads 2]

Cases: the Stanford bunny's bun000 against bun045 (placed by bun.conf: real scans); a synthetic terrain
(100 x 100 units, noise 0.01) against a second sampling of it with a 0.3-unit bump, every reference point a
core point (1 M and 10 M points each; the scales shrink with the spacing, so that a cylinder holds ~20 points
and a normal's ball ~80 at either size; terrain-10m-dense keeps the 1 M case's scales: ten times the points in
every neighbourhood). Times are of the computation alone (trees, normals, cylinders or
nearest neighbours), not of reading files; CloudCompare's from its own log lines; M3C2's on fewer than 100,000
core points the median of three rounds, each of five runs on our side then five on py4dgeo's (the machine's
load moves both alike). C2C's agreement is given twice:
on the clouds as they are (CloudCompare rounds its input to float32 coordinates) and on the same clouds rounded
to float32 first, on both sides (the two computations alone). Each case's peak memory is
that of a child process running our whole `compare()` (core points, normals, both epochs' cylinders)."""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFENV = ROOT / ".refenv" / "bin" / "python"
sys.path.insert(0, str(ROOT))


def terrain(n: int, seed: int, bump: bool) -> np.ndarray:
    r = np.random.default_rng(seed)
    xy = r.random((n, 2)) * 100.0
    z = 2 * np.sin(xy[:, 0] / 7) + 1.5 * np.cos(xy[:, 1] / 5) + r.normal(0, 0.01, n)
    if bump:
        z += 0.3 * np.exp(-((xy - 50.0) ** 2).sum(1) / (2 * 5.0**2))
    return np.c_[xy, z]


def case(name: str):
    """(reference, compared, M3C2 parameters) of a case."""
    if name == "bunny":
        from scanqc.registration import load_points
        from scanqc.registration.transforms import apply, read_stanford_conf

        b = ROOT / "samples" / "bunny"
        conf = read_stanford_conf(str(b / "bun.conf"))
        A, B = (apply(conf[f"{n}.ply"], load_points(b / f"{n}.ply").points) for n in ("bun000", "bun045"))
        # 5 slabs of py4dgeo's cylinder (an odd number: see docs/benchmarks.md on its even-slab boundary)
        return A, B, {"projection_scale": 0.0032, "normal_scales": [0.0064], "max_depth": 0.008}
    n = {"terrain-1m": 1_000_000, "terrain-10m": 10_000_000, "terrain-10m-dense": 10_000_000}[name]
    if name.endswith("-dense"):  # the 1 M case's scales at ten times its density: ten times the points each
        return (
            terrain(n, 1, False),
            terrain(n, 2, True),
            {"projection_scale": 0.5, "normal_scales": [1.0], "max_depth": 1.25},
        )
    k = float(np.sqrt(1e6 / n))  # scales shrink with the spacing: every cylinder holds ~20 points, every ball ~80
    p = {"projection_scale": 0.5 * k, "normal_scales": [1.0 * k], "max_depth": 1.25 * k}
    return terrain(n, 1, False), terrain(n, 2, True), p


def ours_m3c2(A, B, core, p, repeat: int = 1) -> tuple[dict, float]:
    """Our whole compare() with py4dgeo's parameters (the spacing and roughness it measures included): the
    median of ``repeat`` runs."""
    from scanqc.registration.inspection.compare import compare
    from scanqc.registration.inspection.comparison import CompareConfig

    cfg = CompareConfig(
        projection_scale=p["projection_scale"],
        normal_scales=tuple(p["normal_scales"]),
        max_depth=p["max_depth"],
        registration_error=0.0,
    )
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = compare(A, B, core_points=core, config=cfg)
        times.append(time.perf_counter() - t0)
    return {k: getattr(r, k) for k in ("distance", "lod", "n1", "n2", "s1", "s2", "normals")}, float(np.median(times))


def py4dgeo_m3c2(A, B, core, p, threads: int, repeat: int = 1) -> tuple[dict | None, float]:
    if not REFENV.exists():
        return None, float("nan")
    with tempfile.TemporaryDirectory() as d:
        for k, v in (("ref", A), ("cmp", B), ("core", core)):
            np.save(Path(d) / f"{k}.npy", v)
        (Path(d) / "params.json").write_text(
            json.dumps({**p, "registration_error": 0.0, "threads": threads, "repeat": repeat})
        )
        subprocess.run(
            [str(REFENV), str(ROOT / "bench" / "_py4dgeo_m3c2.py"), d], check=True, capture_output=True, cwd=d
        )
        q = dict(np.load(Path(d) / "py4dgeo.npz"))
        return q, json.loads((Path(d) / "py4dgeo.json").read_text())["seconds"]


def ours_c2c(A, B) -> tuple[np.ndarray, float]:
    from scanqc.registration.inspection.compare import compare
    from scanqc.registration.inspection.comparison import CompareConfig

    t0 = time.perf_counter()
    d = compare(A, B, config=CompareConfig(method="c2c")).distance
    return d, time.perf_counter() - t0


def cloudcompare_c2c(A, B) -> tuple[np.ndarray | None, float]:
    """CloudCompare's C2C of B (compared) to A (reference): its distances and its own two timing lines."""
    from scanqc.registration import PointCloud, save_points

    with tempfile.TemporaryDirectory() as d:
        save_points(Path(d) / "ref.ply", PointCloud(A))
        save_points(Path(d) / "cmp.ply", PointCloud(B))
        cmd = ["CloudCompare", "-SILENT", "-AUTO_SAVE", "OFF", "-C_EXPORT_FMT", "ASC", "-PREC", "12", "-SEP", "SPACE"]
        cmd += ["-O", "cmp.ply", "-O", "ref.ply"]
        cmd += ["-C2C_DIST", "-SAVE_CLOUDS"]
        env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
        try:
            log = subprocess.run(cmd, cwd=d, env=env, capture_output=True, text=True, timeout=3600).stdout
        except (OSError, subprocess.TimeoutExpired):
            return None, float("nan")
        secs = sum(
            float(s) for s in re.findall(r"\[(?:computeApproxDistances|ComputeDistances)\] Time: ([\d.]+) s", log)
        )
        out = next(Path(d).glob("cmp_C2C_DIST*.asc"), None)
        if out is None:
            return None, secs
        return np.fromfile(out, sep=" ").reshape(len(B), -1)[:, -1], secs  # x y z distance, in input order


def peak_memory_gb(name: str) -> float:
    """Peak RSS of a child running our whole compare() on the case (every reference point a core point): its
    VmHWM, not getrusage's maxrss, which Linux carries over from the parent's RSS at the fork into the exec."""
    code = (
        (
            "import sys; sys.path.insert(0, '{root}'); from bench.compare import case; "
            "from scanqc.registration.inspection.compare import compare; "
            "from scanqc.registration.inspection.comparison import CompareConfig; import numpy as np; "
            "A, B, p = case('{name}'); "
            "r = compare(A, B, core_points=A, config=CompareConfig(projection_scale=p['projection_scale'], "
            "normal_scales=tuple(p['normal_scales']), max_depth=p['max_depth'], registration_error=0.0)); "
            "from bench._peak import own_peak_mb; print(r.status, own_peak_mb())"
        )
        .replace("{root}", str(ROOT))
        .replace("{name}", name)
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return float(out[-1]) / 1024


def agreement(ours: dict, ref: dict) -> dict:
    both = np.isfinite(ours["distance"]) & np.isfinite(ref["distance"])
    same_n = both & (ours["n1"] == ref["n1"]) & (ours["n2"] == ref["n2"])
    scale = float(np.nanmax(np.abs(ours["distance"])))
    dd = np.abs(ours["distance"][same_n] - ref["distance"][same_n])
    lod = both & same_n & (ours["n1"] >= 2) & (ours["n2"] >= 2)
    return {
        "core": len(both),
        "both": int(both.sum()),
        "ours_only": int((np.isfinite(ours["distance"]) & ~np.isfinite(ref["distance"])).sum()),
        "theirs_only": int((~np.isfinite(ours["distance"]) & np.isfinite(ref["distance"])).sum()),
        "counts_differ": int((both & ~same_n).sum()),
        "normals_flipped": int((np.einsum("ij,ij->i", ours["normals"][both], ref["normals"][both]) < 0).sum()),
        "distance_max_rel": float(dd.max() / scale) if len(dd) else float("nan"),
        "lod_max_rel": float(np.abs(ours["lod"][lod] - ref["lod"][lod]).max() / scale) if lod.any() else float("nan"),
    }


def run(name: str, threads: int) -> dict:
    A, B, p = case(name)
    core = A if name != "bunny" else A[::4]
    ours_m3c2(A[:5000], B[:5000], A[:100], p)  # the kernels loaded (compiled once by setup), not timed
    ours_c2c(A[:5000], B[:5000])
    rounds = 3 if len(core) < 100_000 else 1  # small cases: three rounds of five runs a side, in turn
    times: tuple[list, list] = ([], [])
    for _ in range(rounds):
        m_ours, t = ours_m3c2(A, B, core, p, 5 if rounds > 1 else 1)
        times[0].append(t)
        m_ref, t = py4dgeo_m3c2(A, B, core, p, threads, 5 if rounds > 1 else 1)
        times[1].append(t)
    t_ours, t_ref = float(np.median(times[0])), float(np.median(times[1]))
    c_ours, tc_ours = ours_c2c(A, B)
    c_ref, tc_ref = cloudcompare_c2c(A, B)
    row = {"case": name, "points": len(A), "core": len(core), "m3c2_ours_s": t_ours, "m3c2_py4dgeo_s": t_ref}
    row["m3c2_ratio"] = t_ours / t_ref
    row["m3c2"] = agreement(m_ours, m_ref) if m_ref is not None else None
    row.update({"c2c_ours_s": tc_ours, "c2c_cloudcompare_s": tc_ref, "c2c_ratio": tc_ours / tc_ref})
    if c_ref is not None:
        row["c2c_max_rel"] = float(np.max(np.abs(c_ours - c_ref)) / np.max(c_ours))
        # the same clouds held in float32 on both sides (CloudCompare's own coordinates): what is left is the
        # two computations, not CloudCompare's rounding of its input
        A32, B32 = (X.astype(np.float32).astype(np.float64) for X in (A, B))
        (c_ours32, _), (c_ref32, _) = ours_c2c(A32, B32), cloudcompare_c2c(A32, B32)
        if c_ref32 is not None:
            row["c2c_max_rel_float32_inputs"] = float(np.max(np.abs(c_ours32 - c_ref32)) / np.max(c_ours32))
    row["peak_memory_gb"] = peak_memory_gb(name)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="bunny,terrain-1m")
    ap.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    args = ap.parse_args()
    for name in args.cases.split(","):
        row = run(name, args.threads)
        print(json.dumps(row), flush=True)
    print(f"peak RSS of this run: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GB")


if __name__ == "__main__":
    main()
