"""`scanqc odometry FRAMES_DIR --out DIR`: a LiDAR sequence to a trajectory and a map; `scanqc trajectory-error
ESTIMATE GROUND_TRUTH`: a trajectory against its ground truth (KITTI pose files)."""

from __future__ import annotations

from inspect import Signature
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
from scanqc.app.requests import OdometryRequest


def trajectory_error(**kw) -> None:
    """ATE (RMSE after the best rigid alignment) and KITTI's relative errors (translation % and rotation deg/m
    over 100-800 m segments, or 10-80 % of a shorter path), as evo and the KITTI devkit compute them."""
    from scanqc.registration.sequence.trajectory import read_kitti, trajectory_error

    with running(kw["quiet"]):
        err = trajectory_error(read_kitti(kw["estimate"]), read_kitti(kw["ground_truth"]))
    emit(err.to_dict(), kw["as_json"], _print)
    raise typer.Exit(EXIT_OK)


trajectory_error.__signature__ = Signature(  # type: ignore[attr-defined]
    [
        arg("estimate", Path, "The estimated trajectory: a KITTI pose file (a row-major 3x4 pose a line)."),
        arg("ground_truth", Path, "The true trajectory, frame by frame: a KITTI pose file."),
        *TERMINAL,
    ]
)


def _print(d: dict) -> None:
    a, k = d["ate"], d["kitti"]
    typer.echo(f"{d['frames']} frames, path {d['path_length']:.6g}")
    typer.echo(f"  ATE   rmse {a['rmse']:.6g}  mean {a['mean']:.6g}  max {a['max']:.6g}")
    if k["translation_pct"] is None:
        typer.echo("  KITTI relative errors: the path is too short for a segment")
        return
    lengths = ", ".join(f"{v:g}" for v in k["lengths"])
    typer.echo(
        f"  KITTI translation {k['translation_pct']:.4f} %  rotation {k['rotation_deg_per_m']:.6f} deg/m "
        f"({k['segments']} segments of {lengths})"
    )


@takes(
    OdometryRequest,
    before=(
        arg(
            "frames",
            Path,
            "A folder of frames in name order (KITTI .bin x y z intensity, PCD, PLY, LAS/LAZ), or a ROS 1 bag / "
            "ROS 2 bag folder (sensor_msgs/PointCloud2).",
        ),
    ),
    after=(
        opt("out", Path, ..., help="Write poses.txt, trajectory.tum, map.laz and summary.json here."),
        opt("topic", str | None, None, help="A bag's PointCloud2 topic (default: its only one)."),
        *TERMINAL,
    ),
)
def odometry(**kw) -> None:
    """Frame-to-map LiDAR odometry (KISS-ICP's scheme on our ICP core: constant-velocity prediction, robust ICP
    against a voxel map around the sensor, an adaptive threshold) with loop closure (Scan Context, verified by
    registration, a pose graph): poses.txt (KITTI), trajectory.tum, map.laz, summary.json. A frame that cannot
    be registered keeps the prediction and is flagged; one that cannot be read is skipped; both are said.
    Exit 1 when more than half the frames could not be registered."""
    from scanqc.app.odometry_out import odometry_folder

    options, rest = split(OdometryRequest, kw)
    req = request(OdometryRequest, **options)
    out = rest["out"]
    out_folder(out)
    with running(rest["quiet"]) as bar:
        try:
            result, summ = odometry_folder(
                rest["frames"], out, config=req.to_config(), topic=rest["topic"], on_progress=bar
            )
        except OSError as exc:
            fail_input(f"cannot write to {out}: {exc.strerror or exc}")
    for name, why in summ["skipped"].items():
        typer.echo(f"skipped: {name}: {why}", err=True)
    emit(summ, rest["as_json"], _print_odometry)
    raise typer.Exit(EXIT_OK if summ["status"] == "ok" else EXIT_FAILED)


def _print_odometry(s: dict) -> None:
    typer.echo(f"{s['status'].upper()}: {s['reason']}")
    if s.get("frames_per_second"):
        typer.echo(f"  {s['frames_per_second']:.1f} frames a second; map {s['map_points']:,} points")
    for name, why in list(s["flagged"].items())[:20]:
        typer.echo(f"  flagged {name}: {why}")
    for k, v in s["files"].items():
        typer.echo(f"  {k}: {v}")
