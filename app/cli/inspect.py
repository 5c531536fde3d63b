"""`scanqc inspect SCAN CAD` and `scanqc inspect-batch CAD SCAN...`: the same inspection, once or
once per scan, from the same request model."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..requests import InspectRequest, Unit
from .common import EXIT_FAILED, EXIT_OK, JSON_OPTION, QUIET_OPTION, emit, option, read_init, request, running

CAD_HELP = "Nominal CAD: STL, OBJ, OFF, PLY, GLB or STEP."
R = InspectRequest


def inspect(
    scan: Path = typer.Argument(..., help="Scan of the part (points: PLY, PCD, XYZ/PTS/CSV, NPY; or a mesh, as its vertices)."),
    cad: Path = typer.Argument(..., help=CAD_HELP),
    tolerance: Optional[float] = option(R, "tolerance"),
    upper: Optional[float] = option(R, "upper"),
    lower: Optional[float] = option(R, "lower"),
    pass_pct: float = option(R, "pass_pct"),
    unsigned: bool = option(R, "unsigned"),
    scan_units: Optional[Unit] = option(R, "scan_units"),
    cad_units: Optional[Unit] = option(R, "cad_units"),
    init: Optional[Path] = typer.Option(None, "--init", help="Known 4x4 T_cad_scan (text or JSON): skips the global stage."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write deviations.csv, deviation.ply, summary.json, report.html, report.pdf here."),
    color_range: Optional[float] = option(R, "range", "--range"),
    seed: int = option(R, "seed"),
    as_json: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Inspect SCAN against CAD: best fit, signed deviation per point, verdict and report."""
    from ..tasks import inspect_files

    req = request(R, tolerance=tolerance, upper=upper, lower=lower, pass_pct=pass_pct, unsigned=unsigned,
                  scan_units=scan_units, cad_units=cad_units, init=read_init(init), range=color_range, seed=seed)
    with running(quiet) as bar:
        result, summ = inspect_files(req, scan, cad, out=out, on_progress=bar)
    emit(summ, as_json, _print_inspection)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def inspect_batch(
    cad: Path = typer.Argument(..., help=CAD_HELP),
    scans: list[Path] = typer.Argument(..., help="Scans of parts to inspect against CAD."),
    tolerance: Optional[float] = option(R, "tolerance"),
    upper: Optional[float] = option(R, "upper"),
    lower: Optional[float] = option(R, "lower"),
    pass_pct: float = option(R, "pass_pct"),
    unsigned: bool = option(R, "unsigned"),
    scan_units: Optional[Unit] = option(R, "scan_units"),
    cad_units: Optional[Unit] = option(R, "cad_units"),
    color_range: Optional[float] = option(R, "range", "--range"),
    seed: int = option(R, "seed"),
    out: Optional[Path] = typer.Option(None, "--out", help="One report folder per scan here (named by the scan's file name)."),
    as_json: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Inspect many scans against one CAD (the same work as `inspect`, once per scan); a scan that
    cannot be read or fitted is reported and the rest still inspected (exit 1 then)."""
    from registration import InputError, load_mesh

    from ..tasks import inspect_files

    req = request(R, tolerance=tolerance, upper=upper, lower=lower, pass_pct=pass_pct, unsigned=unsigned,
                  scan_units=scan_units, cad_units=cad_units, range=color_range, seed=seed)
    rows: list[dict] = []
    used: set[str] = set()
    with running(quiet) as bar:
        mesh = load_mesh(cad)
        for k, scan in enumerate(scans):
            sub = lambda st, f, m, k=k: bar(st, (k + f) / len(scans), f"[{k + 1}/{len(scans)}] {m}")  # noqa: E731
            folder = None if out is None else out / _unique_stem(scan, used)
            try:
                r, summ = inspect_files(req, scan, cad, out=folder, cad_mesh=mesh, on_progress=sub)
            except InputError as exc:
                rows.append({"scan": str(scan), "status": "bad_input", "verdict": None, "reason": str(exc)})
                continue
            rows.append({"scan": str(scan), "status": r.status, "verdict": r.verdict, "reason": r.reason,
                         "within_tolerance_pct": None if r.stats is None else r.stats.within_tolerance_pct,
                         "files": summ.get("files")})
    ok = all(row["status"] == "ok" for row in rows)
    counts = {v: sum(row["verdict"] == v for row in rows) for v in ("pass", "fail")}
    counts["not_inspected"] = sum(row["status"] != "ok" for row in rows)
    result = {"status": "ok" if ok else "partial", "cad": str(cad), "tolerance": tolerance, "request": req.model_dump(),
              "results": rows, "counts": counts}
    emit(result, as_json, _print_batch)
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


def _unique_stem(path: Path, used: set) -> str:
    """A report folder name from the scan's file name, never a path, unique within the batch."""
    stem = "".join(c if c.isalnum() or c in "._-" else "_" for c in path.stem).lstrip(".") or "scan"
    name, k = stem, 2
    while name in used:
        name, k = f"{stem}-{k}", k + 1
    used.add(name)
    return name


def _print_batch(result: dict) -> None:
    for row in result["results"]:
        head = (row["verdict"] or row["status"]).upper()
        typer.echo(f"{head:<10} {row['scan']}: {row['reason']}")
    c = result["counts"]
    typer.echo(f"{c['pass']} pass, {c['fail']} fail, {c['not_inspected']} not inspected")


def _print_inspection(s: dict) -> None:
    head = s["verdict"].upper() if s["verdict"] else "FAILED"
    typer.echo(f"{head}: {s['reason']}")
    st = s["stats"]
    if st:
        typer.echo(
            f"n {st['n']}  mean {st['mean']:+.4g}  std {st['std']:.4g}  RMS {st['rms']:.4g}  min {st['min']:+.4g}  "
            f"max {st['max']:+.4g}  p05 {st['p05']:+.4g}  p50 {st['p50']:+.4g}  p95 {st['p95']:+.4g}"
        )
        typer.echo(f"within {st['within_tolerance_pct']:.2f}%  above {st['above_pct']:.2f}%  below {st['below_pct']:.2f}%")
    for i, r in enumerate(s["regions"][:5]):
        c = ", ".join(f"{v:.4g}" for v in r["center"])
        typer.echo(f"region {i + 1}: {r['kind']} at ({c}), {r['n_points']} points, max {r['max_deviation']:+.4g}")
    t = s["timings"]
    typer.echo(f"time: align {t['align_s']:.2f}s  fit {t['fit_s']:.2f}s  deviation {t['deviation_s']:.2f}s  total {t['total_s']:.2f}s")
    for k, v in (s.get("files") or {}).items():
        typer.echo(f"{k}: {v}")
