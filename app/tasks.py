"""The jobs every front end runs: one function per job kind, from a request model and file paths
to the library's result and the JSON summary (the CLI's ``--json`` object, the API job's
``result``). The CLI, the API workers, the batches and the UI call these, never their own copies."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from scanqc.app.requests import AlignRequest, InspectRequest, StitchRequest

Progress = Callable[[str, float, str], None]


def _quiet(stage: str, fraction: float, message: str) -> None:
    pass


def load_scan(path, *, name: str | None = None):
    """A scan for inspection: a cloud, or a mesh's vertices (a scan delivered as a mesh)."""
    from scanqc.registration import Mesh, PointCloud, load

    g = load(path)
    return PointCloud(g.vertices, None, None, name or str(path)) if isinstance(g, Mesh) else g


def align_files(
    req: AlignRequest, source, target, *, save_aligned: Path | None = None, on_progress: Progress = _quiet
) -> tuple[object, dict]:
    """Register SOURCE onto TARGET; writes the moved source to ``save_aligned`` only when trusted."""
    from scanqc.app.outputs import writable_file
    from scanqc.registration import __version__, align, load

    if save_aligned is not None:
        writable_file(save_aligned, what="--save-aligned")
    src, tgt = load(source), load(target)
    result = align(src, tgt, config=req.to_config(), seed=req.seed, T_init=req.T_init(), on_progress=on_progress)
    out = result.to_dict()
    out.update(
        {"source": str(source), "target": str(target), "config": req.to_config().to_dict(), "version": __version__}
    )
    if save_aligned is not None and result.ok:
        out["aligned"] = _save_aligned(src, result.T_target_source, save_aligned)
    return result, out


def _save_aligned(src, T, path: Path) -> str:
    from scanqc.registration import Mesh, save_mesh, save_points
    from scanqc.registration.transforms import apply

    if isinstance(src, Mesh):
        save_mesh(path, Mesh(apply(T, src.vertices), src.faces, src.name))
    else:
        save_points(path, src.transformed(T))
    return str(path)


def inspect_files(
    req: InspectRequest,
    scan,
    cad,
    *,
    out: Path | None = None,
    scan_name: str | None = None,
    cad_name: str | None = None,
    callouts=None,
    on_progress: Progress = _quiet,
    cad_mesh=None,
) -> tuple[object, dict]:
    """Inspect SCAN against CAD; with ``out`` every report file is written there."""
    from scanqc.app.outputs import display_name, writable_dir
    from scanqc.registration import load_mesh
    from scanqc.registration.inspection.deviation import Surface
    from scanqc.registration.inspection.pipeline import inspect

    if out is not None:
        writable_dir(out, create=False)
    # The scan is read on a thread (I/O and numpy: the GIL mostly free) while this one reads, repairs and prepares
    # the CAD for distances (Open3D's import and the compiled kernels' start: Python, the GIL held).
    on_progress("prepare", 0.01, "reading the scan and preparing the CAD")
    with ThreadPoolExecutor(1, thread_name_prefix="scanqc-read") as pool:
        cloud = pool.submit(load_scan, scan, name=scan_name)
        mesh = cad_mesh if cad_mesh is not None else load_mesh(cad)
        mesh, repair = repaired_cad(mesh, req, on_progress)
        surface = Surface(mesh)
        cloud = cloud.result()
    result = inspect(
        cloud,
        mesh,
        config=req.to_config(),
        T_init=req.T_init(),
        seed=req.seed,
        on_progress=on_progress,
        surface=surface,
        overwrite_scan=True,
    )  # (the cloud read here: moved in place, no second copy)
    return result, report_inspection(
        result,
        req,
        mesh,
        out=out,
        scan_name=display_name(scan_name or scan),
        cad_name=display_name(cad_name or cad),
        callouts=callouts,
        on_progress=on_progress,
        cad_repair=repair,
    )


def repaired_cad(mesh, req: InspectRequest, on_progress: Progress = _quiet):
    """With ``repair_cad``, a CAD mesh made closed and manifold (scanqc.registration.mesh.watertight) and what
    was done, for the report; a STEP part (exact surfaces) is left as it is, and that is said."""
    if not req.repair_cad:
        return mesh, None
    if mesh.brep is not None:
        return mesh, "not applied: a STEP part's exact surfaces need no repair"
    from scanqc.registration.mesh.watertight import make_watertight

    on_progress("cad", 0.01, f"repairing the CAD mesh ({len(mesh.faces):,} triangles)")
    fixed, rep = make_watertight(mesh)
    return fixed, rep.summary


def report_inspection(
    result,
    req: InspectRequest,
    mesh,
    *,
    out,
    scan_name: str,
    cad_name: str,
    callouts=None,
    on_progress: Progress = _quiet,
    cad_repair: str | None = None,
) -> dict:
    """The inspection's summary, and its report files when ``out`` is given (``cad_repair``: what
    --repair-cad did, said in the report)."""
    fields = {**req.report_fields(), **({"cad_repair": cad_repair} if cad_repair else {})}
    if out is None:
        from scanqc.app.report.writers import summary

        summ = summary(result, scan_path=scan_name, cad_path=cad_name, fields=fields)
    else:
        from scanqc.app.report import write_all

        on_progress("report", 0.97, f"writing reports to {out}")
        summ = write_all(
            result,
            Path(out),
            scan_path=scan_name,
            cad_path=cad_name,
            cad_mesh=mesh,
            callouts=callouts,
            color_range=req.range,
            fields=fields,
            csv=req.csv,
        )
    return summ


def stitch_paths(
    req: StitchRequest, paths, out: Path, *, names=None, on_progress: Progress = _quiet
) -> tuple[object, dict]:
    """Stitch the files and write poses.json, merged.ply, fused.ply and summary.json into ``out``."""
    from scanqc.app.outputs import display_name, writable_dir
    from scanqc.app.stitch_out import write_stitch
    from scanqc.registration import stitch_files

    writable_dir(out, create=False)
    config = req.to_config()
    result = stitch_files([str(p) for p in paths], names=names, config=config, seed=req.seed, on_progress=on_progress)
    if not any(s.status != "unreadable" for s in result.scans):
        from scanqc.registration import InputError

        raise InputError("no scan could be read (" + "; ".join(f"{s.name}: {s.reason}" for s in result.scans) + ")")
    on_progress("write", 0.99, f"writing {out}")
    summ = write_stitch(result, Path(out), inputs=[display_name(n) for n in (names or paths)], config=config)
    return result, summ


def rgbd_folder(req, folder: Path, out: Path, *, intrinsics: Path | None = None, on_progress: Progress = _quiet):
    """An RGB-D sequence to trajectory.log, fused.ply and summary.json in ``out``: (result, summary)."""
    import json

    import numpy as np

    from scanqc.app.outputs import writable_dir
    from scanqc.registration import save_mesh
    from scanqc.registration.rgbd.reconstruct import find_sequence, read_intrinsics, reconstruct, write_trajectory_log

    writable_dir(out, create=False)
    K = read_intrinsics(intrinsics) if intrinsics is not None else None
    seq = find_sequence(folder, K=K, depth_scale=req.depth_scale)
    result = reconstruct(seq, keyframe_every=req.keyframe_every, voxel=req.voxel, say=on_progress)
    on_progress("write", 0.99, f"writing {out}")
    Path(out).mkdir(parents=True, exist_ok=True)
    write_trajectory_log(Path(out) / "trajectory.log", result.poses)
    files = {"trajectory": "trajectory.log"}
    if result.mesh is not None:
        save_mesh(Path(out) / "fused.ply", result.mesh)
        files["mesh"] = "fused.ply"
    summ = {
        **result.to_dict(),
        "layout": seq.layout,
        "frames": [f.depth.name for f in seq.frames],
        "intrinsics": np.asarray(seq.K).tolist(),
        "depth_scale": seq.depth_scale,
        "files": files,
        "reason": result.reason,
    }
    (Path(out) / "summary.json").write_text(json.dumps(summ, indent=1))
    return result, summ
