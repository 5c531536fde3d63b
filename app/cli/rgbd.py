"""`scanqc rgbd FOLDER --out DIR`."""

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
from scanqc.app.requests import RgbdRequest


@takes(
    RgbdRequest,
    before=(
        arg(
            "folder",
            Path,
            "An RGB-D sequence: color/ + depth/ + a camera JSON (Redwood, Open3D), or rgb.txt + depth.txt (TUM).",
        ),
    ),
    after=(
        opt("out", Path, ..., help="Write trajectory.log, fused.ply and summary.json here."),
        opt(
            "intrinsics",
            Path | None,
            None,
            help="Camera intrinsics: Open3D's PinholeCameraIntrinsic JSON or {fx, fy, cx, cy}.",
        ),
        *TERMINAL,
    ),
)
def rgbd(**kw) -> None:
    """Camera poses and a coloured mesh from an RGB-D sequence: colored ICP odometry, a keyframe pose graph
    with loop closures, TSDF fusion with colour. Poses are camera-to-world, the first frame the identity."""
    from scanqc.app.tasks import rgbd_folder

    options, rest = split(RgbdRequest, kw)
    req = request(RgbdRequest, **options)
    out = rest["out"]
    out_folder(out)
    with running(rest["quiet"]) as bar:
        try:
            result, summ = rgbd_folder(req, rest["folder"], out, intrinsics=rest["intrinsics"], on_progress=bar)
        except OSError as exc:
            fail_input(f"cannot write to {out}: {exc.strerror or exc}")
    for k, why in result.left_out.items():
        typer.echo(f"left out: frame {k}: {why}", err=True)
    emit(summ, rest["as_json"], _print)
    raise typer.Exit(EXIT_OK if result.ok and not result.left_out else EXIT_FAILED)


def _print(s: dict) -> None:
    typer.echo(f"{s['status'].upper()}: {s['reason']}")
    for name, p in zip(s["frames"], s["poses"]):
        typer.echo(f"  {name:<20} " + ("left out" if p is None else "t = " + " ".join(f"{r[3]: .4f}" for r in p[:3])))
    if s["files"].get("mesh"):
        typer.echo(f"mesh: {s['files']['mesh']} ({s['mesh']['triangles']} triangles)")
