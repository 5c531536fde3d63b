"""Ten million points: `scanqc inspect` of 1, 3 and 10 M-point scans of a 150 mm part against
CloudCompare's `-C2M_DIST` on the same two files (already aligned), side by side in one run.

    python bench/scale.py [--points 1e6 3e6 1e7] [--cad rocker-arm] [--no-csv]

The CAD is a real part from ../shared/data/cad (rocker-arm, scaled to 150 mm tall), written as
STL; each scan is ray-cast on it from four viewpoints (scan-line order, 0.02 mm noise, a few
0.2-0.5 mm bumps and dents, bench/deviation.py's make_scan) and written as binary PLY, in the CAD's
frame. Ours: the whole `scanqc inspect SCAN CAD --tolerance 0.1 --out DIR` (load, alignment,
deviations, statistics, regions, features of the STL, every report file), run in a fresh process;
its wall time and peak resident memory (/usr/bin/time -v), and per stage the time and the peak RSS reached by
the stage's end (the progress callback's stages). CloudCompare: its whole process (load both files,
C2M distances, save the cloud with its distances: `-C2M_DIST -SAVE_CLOUDS`, binary PLY), wall and
peak RSS. Both start with the input files on disk (``os.sync()`` after writing them), as a user's
files are. Prints one table row per size and the growth of each from the smallest size.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def child(scan: str, cad: str, out: str, csv: bool) -> None:
    """Run the real command, ``scanqc inspect SCAN CAD --tolerance 0.1 --out OUT [--no-csv] --json``
    (scanqc.app.cli.main: its process-wide settings and exit included), recording each stage's end through
    the task it calls (scanqc.app.tasks.inspect_files)."""
    t0 = time.perf_counter()
    marks = []

    def mark(stage):
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        if not marks or marks[-1][0] != stage:
            marks.append([stage, time.perf_counter() - t0, rss])
        else:
            marks[-1][1:] = [time.perf_counter() - t0, rss]

    import scanqc.app.cli
    import scanqc.app.tasks

    mark("import")
    task = scanqc.app.tasks.inspect_files

    def recorded(*a, on_progress=None, **kw):
        def both(stage, frac, msg):
            mark(stage)
            if on_progress is not None:
                on_progress(stage, frac, msg)

        result = task(*a, on_progress=both, **kw)
        mark("done")
        sys.stderr.write(
            "SCALE "
            + json.dumps(
                {"status": result[0].status, "n": result[1]["stats"]["n"] if result[0].ok else 0, "marks": marks}
            )
            + "\n"
        )
        return result

    scanqc.app.tasks.inspect_files = recorded
    sys.argv = ["scanqc", "inspect", scan, cad, "--tolerance", "0.1", "--out", out, "--json"] + ["--no-csv"] * (not csv)
    with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):
        scanqc.app.cli.main()


def run_measured(cmd: list[str], **kw) -> tuple[float, float, subprocess.CompletedProcess]:
    """Through /usr/bin/time -v (its "Maximum resident set size" is this command's own peak)."""
    t0 = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t0
    kb = [int(line.split(":")[1]) for line in p.stderr.splitlines() if "Maximum resident set size" in line]
    return wall, (kb[-1] / 1024 if kb else float("nan")), p


def cloudcompare(scan: Path, cad: Path, work: Path) -> tuple[float, float]:
    exe = shutil.which("CloudCompare") or shutil.which("cloudcompare")
    if exe is None:
        raise SystemExit("CloudCompare not found: apt-get install cloudcompare")
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    wall, rss, p = run_measured(
        [
            exe,
            "-SILENT",
            "-AUTO_SAVE",
            "OFF",
            "-C_EXPORT_FMT",
            "PLY",
            "-O",
            str(scan),
            "-O",
            str(cad),
            "-C2M_DIST",
            "-SAVE_CLOUDS",
        ],
        cwd=work,
        env=env,
        timeout=3600,
    )
    if p.returncode != 0 or not list(work.glob("*C2M_DIST*")):
        raise SystemExit(f"CloudCompare failed:\n{(p.stdout + p.stderr)[-2000:]}")
    return wall, rss


def make_files(n: int, cad_name: str, work: Path) -> tuple[Path, Path]:
    import trimesh

    from bench.cases import DATA
    from bench.deviation import make_scan
    from scanqc.registration import Mesh, PointCloud, load_mesh, save_points

    src = next((DATA / "cad").glob(f"{cad_name}.*"))
    m = load_mesh(src)
    s = 150.0 / float(m.vertices[:, 2].max() - m.vertices[:, 2].min())
    cad = Mesh(m.vertices * s, m.faces, "cad")
    trimesh.Trimesh(cad.vertices, cad.faces, process=False).export(str(work / "cad.stl"))
    save_points(work / "scan.ply", PointCloud(make_scan(cad, n), None, None, "scan"))
    return work / "scan.ply", work / "cad.stl"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=float, nargs="+", default=[1e6, 3e6, 1e7])
    ap.add_argument("--cad", default="rocker-arm")
    ap.add_argument("--no-csv", action="store_true", help="ours without deviations.csv (--no-csv)")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child, csv=not args.no_csv)
        return 0
    rows = []
    for n in map(int, args.points):
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            scan, cad = make_files(n, args.cad, work)
            (work / "out").mkdir()
            cmd = [sys.executable, __file__, "--child", str(scan), str(cad), str(work / "out")] + [
                "--no-csv"
            ] * args.no_csv
            os.sync()  # the files just written are on disk before either side runs: neither pays their write-back
            wall, rss, p = run_measured(cmd, timeout=3600)
            if p.returncode != 0:
                raise SystemExit(f"ours failed:\n{p.stderr[-3000:]}")
            d = json.loads([ln for ln in p.stderr.splitlines() if ln.startswith("SCALE ")][-1][6:])
            (work / "cc").mkdir()
            shutil.copy(scan, work / "cc" / "scan.ply")
            shutil.copy(cad, work / "cc" / "cad.stl")
            os.sync()
            cc_wall, cc_rss = cloudcompare(work / "cc" / "scan.ply", work / "cc" / "cad.stl", work / "cc")
            rows.append((n, wall, rss, cc_wall, cc_rss, d))
            stages = ", ".join(f"{st} {t:.1f} s / {r:.0f} MB" for st, t, r in d["marks"])
            print(
                f"{n:>10,d} points: ours {wall:6.1f} s {rss:6.0f} MB | CloudCompare {cc_wall:6.1f} s {cc_rss:6.0f} MB "
                "| "
                f"ratio {wall / cc_wall:.2f} ({d['status']})\n    stages (end time, peak RSS so far): {stages}",
                flush=True,
            )
    print("\n| points | ours s | ours peak MB | CloudCompare s | CloudCompare peak MB | ratio (time) |")
    print("|---|---|---|---|---|---|")
    for n, wall, rss, cc_wall, cc_rss, _ in rows:
        print(f"| {n:,d} | {wall:.1f} | {rss:.0f} | {cc_wall:.1f} | {cc_rss:.0f} | {wall / cc_wall:.2f} |")
    if len(rows) > 1:
        n0, w0, r0, c0, cr0, _ = rows[0]
        for n, wall, rss, cc_wall, cc_rss, _ in rows[1:]:
            k = n / n0
            print(
                f"x{k:g} points: ours time x{wall / w0:.2f}, memory x{rss / r0:.2f}; CloudCompare time "
                f"x{cc_wall / c0:.2f}, "
                f"memory x{cc_rss / cr0:.2f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
