"""`scanqc align SOURCE TARGET`."""

from __future__ import annotations

from pathlib import Path

import typer

from scanqc.app.cli.common import (
    EXIT_FAILED,
    EXIT_OK,
    TERMINAL,
    arg,
    emit,
    opt,
    read_init,
    request,
    running,
    split,
    takes,
)
from scanqc.app.requests import AlignOptions, AlignRequest


@takes(
    AlignOptions,
    exclude=("save_aligned",),
    before=(
        arg("source", Path, "Scan to move (PLY, PCD, XYZ/PTS/CSV, NPY, or a mesh: STL, OBJ, OFF, PLY, GLB)."),
        arg("target", Path, "Scan or mesh that stays fixed."),
    ),
    after=(
        opt("init", Path | None, None, help="Known 4x4 T_target_source (text or JSON): skips the global stage."),
        opt(
            "save_aligned",
            Path | None,
            None,
            help="Write the source moved into the target frame (PLY/PCD/XYZ, or a mesh format for a mesh).",
        ),
        *TERMINAL,
    ),
)
def align(**kw) -> None:
    """Register SOURCE onto TARGET; prints T_target_source (p_target = R p_source + t)."""
    from scanqc.app.tasks import align_files

    save_aligned = kw.pop("save_aligned")  # a path here, a flag in the model
    options, rest = split(AlignOptions, kw)
    req = request(AlignRequest, **options, init=read_init(rest["init"]), save_aligned=save_aligned is not None)
    with running(rest["quiet"]) as bar:
        result, out = align_files(req, rest["source"], rest["target"], save_aligned=save_aligned, on_progress=bar)
    if save_aligned is not None and not result.ok:
        typer.echo(f"not writing {save_aligned}: registration failed", err=True)
    emit(out, rest["as_json"], _print_human)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _print_human(out: dict) -> None:
    import numpy as np

    typer.echo(f"{out['status'].upper()}: {out['reason']}")
    typer.echo("T_target_source =")
    for row in np.asarray(out["T_target_source"]):
        typer.echo("  " + " ".join(f"{v: .9f}" for v in row))
    typer.echo(
        f"fitness {out['fitness']:.4f}  overlap {out['overlap']:.4f}  inlier RMSE {out['inlier_rmse']:.6g}  "
        f"voxel {out['voxel_size']:.6g}  method {out['method']}"
    )
    lv = "  ".join(f"[{x['voxel']:.4g}: {x['iterations']} it, {x['reason']}]" for x in out["icp_levels"])
    typer.echo(f"ICP levels: {lv}")
    t = out["timings"]
    typer.echo(
        f"time: preprocess {t['preprocess_s']:.2f}s  global {t['global_s']:.2f}s  icp {t['icp_s']:.2f}s  total "
        f"{t['total_s']:.2f}s"
    )
    if "aligned" in out:
        typer.echo(f"aligned source written to {out['aligned']}")
