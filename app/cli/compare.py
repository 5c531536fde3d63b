"""`scanqc compare REFERENCE COMPARED --out DIR [--method c2c|c2m|m3c2]`: change between two epochs, no CAD."""

from __future__ import annotations

from pathlib import Path

import typer

from scanqc.app.cli.common import (
    EXIT_FAILED,
    EXIT_OK,
    TERMINAL,
    arg,
    emit,
    fail_input,
    opt,
    out_folder,
    request,
    running,
    split,
    takes,
)
from scanqc.app.requests import CompareRequest


@takes(
    CompareRequest,
    before=(
        arg("reference", Path, "The reference epoch: a scan, or a mesh (C2M's reference must be one)."),
        arg("compared", Path, "The compared epoch: a scan (a mesh's vertices)."),
    ),
    after=(
        opt("out", Path, ..., help="Write compare.ply, compare.csv, summary.json, report.html and report.pdf here."),
        opt("core_points", Path | None, None, help="M3C2 core points: any point file (instead of --core-spacing)."),
        *TERMINAL,
    ),
)
def compare(**kw) -> None:
    """Compare two epochs of a surface: C2C, C2M or M3C2 (distances along local normals with a level of
    detection: what changed significantly). Exit 1 when the epochs do not overlap or cannot be aligned."""
    from scanqc.app.compare_out import compare_files

    options, rest = split(CompareRequest, kw)
    req = request(CompareRequest, **options)
    out = rest["out"]
    out_folder(out)
    with running(rest["quiet"]) as bar:
        try:
            result, summ = compare_files(
                req, rest["reference"], rest["compared"], out=out, core_points=rest["core_points"], on_progress=bar
            )
        except OSError as exc:
            fail_input(f"cannot write to {out}: {exc.strerror or exc}")
    emit(summ, rest["as_json"], _print)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _print(s: dict) -> None:
    typer.echo(f"{s['status'].upper()}: {s['reason']}")
    st = s.get("stats")
    if st:
        typer.echo(
            f"  distances  n {st['n']:,}  mean {st['mean']:+.6g}  std {st['std']:.6g}  "
            f"p05 {st['p05']:+.6g}  p95 {st['p95']:+.6g}  min {st['min']:+.6g}  max {st['max']:+.6g}"
        )
    if s.get("significant_pct") is not None:
        typer.echo(f"  significant change: {s['significant_pct']:.2f} % of the points with a distance")
    p = s["parameters"]
    shown = ("projection_scale", "normal_scales", "max_depth", "core_spacing", "registration_error", "n_core")
    for k in shown:
        if k in p:
            typer.echo(f"  {k:<19} {p[k]}" + ("  (from the data)" if k in p.get("suggested", ()) else ""))
    for r in s["regions"][:10]:
        c = ", ".join(f"{v:.6g}" for v in r["center"])
        typer.echo(
            f"  {r['label']:<4} {r['n_points']:>7,} points  area {r['area']:.4g}  mean {r['mean']:+.4g}  "
            f"max {r['max']:+.4g}  at ({c})"
        )
    for k, v in s["files"].items():
        typer.echo(f"  {k}: {v}")
