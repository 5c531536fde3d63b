"""`scanqc stitch SCAN... --out DIR`."""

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
from scanqc.app.requests import StitchRequest


@takes(
    StitchRequest,
    before=(
        arg(
            "scans",
            list[Path],
            "Two or more partial scans of one object, same units (PLY, PCD, XYZ/PTS/CSV, NPY, LAS/LAZ, "
            "E57, PTX), or one E57/PTX holding several scans (their stored poses are the starting guess, checked).",
        ),
    ),
    after=(
        opt("out", Path, ..., help="Write poses.json, merged.ply, fused.ply and summary.json here."),
        *TERMINAL,
    ),
)
def stitch(**kw) -> None:
    """Stitch SCANS into one model in the first scan's frame: pairwise + pose graph + multi-view ICP, then fusion.

    A scan that overlaps nothing, a duplicate or an unreadable file is reported and left out; the
    rest is still stitched (exit 1 when anything was left out)."""
    from scanqc.app.tasks import stitch_paths

    options, rest = split(StitchRequest, kw)
    req = request(StitchRequest, **options)
    scans, out = rest["scans"], rest["out"]
    from scanqc.registration.io import MULTI_SCAN_FORMATS

    if len(scans) < 2 and not (scans and scans[0].suffix.lower() in MULTI_SCAN_FORMATS):
        fail_input("give at least two scans to stitch (or one E57 / PTX file of several scans)")
    out_folder(out)
    with running(rest["quiet"]) as bar:
        try:
            result, summ = stitch_paths(req, scans, out, on_progress=bar)
        except OSError as exc:
            fail_input(f"cannot write to {out}: {exc.strerror or exc}")
    for s in result.scans:
        if s.status != "placed":
            typer.echo(f"{s.status}: {s.name}: {s.reason}", err=True)
    emit(summ, rest["as_json"], _print_stitch)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _print_stitch(s: dict) -> None:
    typer.echo(f"{s['status'].upper()}: {s['reason']}")
    for sc in s["scans"]:
        typer.echo(f"  {sc['name']:<28} {sc['status']:<10} {'' if sc['status'] == 'placed' else sc['reason']}")
    kept = [e for e in s["edges"] if e["status"] == "kept"]
    rej = [e for e in s["edges"] if e["status"] == "rejected"]
    typer.echo(
        f"edges: {len(kept)} kept, {len(rej)} rejected, {sum(e['status'] == 'failed' for e in s['edges'])} failed"
    )
    for e in rej:
        typer.echo(f"  rejected {e['source']} -> {e['target']}: {e['reason']}")
    mv = s.get("multiview")
    if mv:
        typer.echo(
            f"multi-view ICP: {mv['pairs']} pairs, {mv['iterations']} it ({mv['reason']}), residual "
            f"{mv['rmse_before']:.4g} -> {mv['rmse_after']:.4g}"
        )
    if s.get("files", {}).get("mesh"):
        typer.echo(f"mesh: {s['files']['mesh']}")
    for w in s["diagnostics"].get("warnings", []):
        typer.echo(f"note: {w}")
    typer.echo("time: " + "  ".join(f"{k[:-2]} {v:.2f}s" for k, v in s["timings"].items()))
    for k, v in (s.get("files") or {}).items():
        typer.echo(f"{k}: {v}")
