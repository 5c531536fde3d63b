"""`scanqc trajectory-error ESTIMATE GROUND_TRUTH`: a trajectory against its ground truth (KITTI pose files)."""

from __future__ import annotations

from inspect import Signature
from pathlib import Path

import typer

from scanqc.app.cli.common import EXIT_OK, TERMINAL, arg, emit, running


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
