"""`scanqc fit POINTS --shape S [--method M]`: one geometric element fitted to a point file."""

from __future__ import annotations

from pathlib import Path

import typer

from scanqc.app.cli.common import EXIT_FAILED, EXIT_OK, TERMINAL, arg, emit, request, running, split, takes
from scanqc.app.requests import FitRequest


@takes(
    FitRequest,
    before=(arg("points", Path, "Points: any file ScanQC reads (PLY, XYZ text, NIST's .ds, LAS, E57, ...)."),),
    after=TERMINAL,
)
def fit(**kw) -> None:
    """Fit a line, plane, circle, sphere, cylinder or cone to points: least squares (checked against NIST's
    reference fits), minimum zone, or a mating envelope. Exit 1 when the points do not determine the shape."""
    from scanqc.registration import fit_shape, load_points

    options, rest = split(FitRequest, kw)
    req = request(FitRequest, **options)
    with running(rest["quiet"]):
        cloud = load_points(rest["points"])
        result = fit_shape(cloud.points, req.shape, method=req.method)
    emit(result.to_dict(), rest["as_json"], _print)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _print(d: dict) -> None:
    if d["status"] != "ok":
        typer.echo(f"FAILED: {d['reason']}")
        return
    typer.echo(f"{d['shape']} ({d['method']}) of {d['n']} points")
    for k, v in d["parameters"].items():
        typer.echo(f"  {k:<15} " + (" ".join(f"{x:.12g}" for x in v) if isinstance(v, list) else f"{v:.12g}"))
    r = d["residuals"]
    typer.echo(f"  residuals       rms {r['rms']:.6g}  min {r['min']:+.6g}  max {r['max']:+.6g}")
    typer.echo(f"  form            {d['form']:.6g}")
