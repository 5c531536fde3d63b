"""`scanqc` command line. Contract (stable): ../shared/DESIGN.md and the README.

Exit codes: 0 success; 1 the computation ran but failed (registration could not be trusted);
2 bad input (unreadable file, unknown format, empty cloud, bad option), with a one-line reason on
stderr and no traceback. With ``--json`` exactly one JSON object is printed on stdout.
"""

from __future__ import annotations

import contextlib
import json
import logging
import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(
    add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
    help="ScanQC: trustworthy 3D scan registration and inspection.",
)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class Method(str, Enum):
    point_to_plane = "point_to_plane"
    point_to_point = "point_to_point"
    gicp = "gicp"


class Fusion(str, Enum):
    tsdf = "tsdf"
    poisson = "poisson"
    none = "none"


class Kernel(str, Enum):
    none = "none"
    huber = "huber"
    tukey = "tukey"


def _version(value: bool) -> None:
    if value:
        from registration import __version__

        typer.echo(f"scanqc {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log details on stderr."),
) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")


def _fail_input(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


@contextlib.contextmanager
def _guarded(bar):
    """Bad input met while computing becomes exit 2 with a one-line reason; the bar is closed."""
    from registration import InputError, ParameterError

    try:
        yield
    except (InputError, ParameterError) as exc:
        bar.close()
        _fail_input(str(exc))
    except MemoryError:
        bar.close()
        _fail_input("not enough memory for these inputs")
    bar.close()


def _read_matrix(path: Path):
    import numpy as np

    from registration.transforms import as_transform

    try:
        M = np.loadtxt(path, dtype=np.float64).reshape(4, 4) if path.suffix != ".json" else np.asarray(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read a 4x4 matrix ({str(exc).splitlines()[0]})") from None
    return as_transform(M, name=str(path))


@app.command()
def align(
    source: Path = typer.Argument(..., help="Scan to move (PLY, PCD, XYZ/PTS/CSV, NPY, or a mesh: STL, OBJ, OFF, PLY, GLB)."),
    target: Path = typer.Argument(..., help="Scan or mesh that stays fixed."),
    voxel: Optional[float] = typer.Option(None, "--voxel", help="Global-stage voxel size in file units (default: from the point spacing)."),
    method: Method = typer.Option(Method.point_to_plane, "--method", help="Fine ICP objective."),
    kernel: Kernel = typer.Option(Kernel.tukey, "--kernel", help="Robust kernel of the fine ICP."),
    trim: Optional[float] = typer.Option(None, "--trim", help="Trimmed ICP: keep this fraction (0.1-1) of the best pairs."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random choices (same inputs + seed = same answer)."),
    init: Optional[Path] = typer.Option(None, "--init", help="Known 4x4 T_target_source (text or JSON): skips the global stage."),
    save_aligned: Optional[Path] = typer.Option(None, "--save-aligned", help="Write the source moved into the target frame (PLY/PCD/XYZ, or a mesh format for a mesh)."),
    as_json: bool = typer.Option(False, "--json", help="Print exactly one JSON object on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Register SOURCE onto TARGET; prints T_target_source (p_target = R p_source + t)."""
    from registration import AlignConfig, ParameterError, align as run_align, load

    from ._stdout import stdout_to_stderr
    from .progress import StderrProgress

    try:
        config = AlignConfig(voxel_size=voxel, method=method.value, kernel=kernel.value, trim=trim)
        T_init = _read_matrix(init) if init is not None else None
    except (ParameterError, ValueError) as exc:
        _fail_input(str(exc))
    bar = StderrProgress(enabled=not quiet)
    with _guarded(bar), stdout_to_stderr():
        src, tgt = load(source), load(target)
        result = run_align(src, tgt, config=config, seed=seed, T_init=T_init, on_progress=bar)
        saved = _save_aligned(src, result, save_aligned) if save_aligned is not None else None

    out = result.to_dict()
    out.update({"source": str(source), "target": str(target), "config": config.to_dict()})
    from registration import __version__

    out["version"] = __version__
    if saved is not None:
        out["aligned"] = saved
    if as_json:
        sys.stdout.write(json.dumps(out, allow_nan=False, default=_json_default) + "\n")
    else:
        _print_human(out)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _json_default(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x).__name__)


def _save_aligned(src, result, path: Path) -> Optional[str]:
    """Write the moved source; refuses when the registration failed (a wrong pose is worse than none)."""
    from registration import Mesh, save_points
    from registration.transforms import apply

    if not result.ok:
        typer.echo(f"not writing {path}: registration failed", err=True)
        return None
    T = result.T_target_source
    if isinstance(src, Mesh):
        import trimesh

        trimesh.Trimesh(apply(T, src.vertices), src.faces, process=False).export(str(path))
    else:
        save_points(path, src.transformed(T))
    return str(path)


def _print_human(out: dict) -> None:
    import numpy as np

    status = out["status"].upper()
    typer.echo(f"{status}: {out['reason']}")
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
        f"time: preprocess {t['preprocess_s']:.2f}s  global {t['global_s']:.2f}s  icp {t['icp_s']:.2f}s  total {t['total_s']:.2f}s"
    )
    if "aligned" in out:
        typer.echo(f"aligned source written to {out['aligned']}")


@app.command()
def inspect(
    scan: Path = typer.Argument(..., help="Scan of the part (points: PLY, PCD, XYZ/PTS/CSV, NPY; or a mesh, as its vertices)."),
    cad: Path = typer.Argument(..., help="Nominal CAD: STL, OBJ, OFF, PLY, GLB or STEP."),
    tolerance: Optional[float] = typer.Option(None, "--tolerance", help="Symmetric band +/- T (CAD units)."),
    upper: Optional[float] = typer.Option(None, "--upper", help="Upper limit of an asymmetric band."),
    lower: Optional[float] = typer.Option(None, "--lower", help="Lower limit of an asymmetric band (negative = inside)."),
    pass_pct: float = typer.Option(99.5, "--pass-pct", help="Pass when at least this % of points is within tolerance."),
    unsigned: bool = typer.Option(False, "--unsigned", help="Report unsigned distances."),
    scan_units: Optional[str] = typer.Option(None, "--scan-units", help="mm, cm, m, inch, ft, um."),
    cad_units: Optional[str] = typer.Option(None, "--cad-units", help="mm, cm, m, inch, ft, um (STEP declares its own)."),
    init: Optional[Path] = typer.Option(None, "--init", help="Known 4x4 T_cad_scan (text or JSON): skips the global stage."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write deviations.csv, deviation.ply, summary.json, report.html, report.pdf here."),
    color_range: Optional[float] = typer.Option(None, "--range", help="Colour range +/- R (default: twice the band)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random choices."),
    as_json: bool = typer.Option(False, "--json", help="Print exactly one JSON object on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Inspect SCAN against CAD: best fit, signed deviation per point, verdict and report."""
    from registration import Mesh, ParameterError, PointCloud, load, load_mesh
    from registration.deviation import Tolerance
    from registration.inspect import InspectConfig, inspect as run_inspect

    from ._stdout import stdout_to_stderr
    from .progress import StderrProgress

    try:
        if tolerance is not None and (upper is not None or lower is not None):
            raise ParameterError("give either --tolerance or --upper/--lower, not both")
        if tolerance is not None:
            tol = Tolerance.symmetric(tolerance)
        elif upper is not None:
            tol = Tolerance(upper, lower if lower is not None else (0.0 if unsigned else -upper))
        else:
            raise ParameterError("a tolerance is required: --tolerance T, or --upper U [--lower L]")
        config = InspectConfig(tol, pass_pct=pass_pct, signed=not unsigned, scan_units=scan_units, cad_units=cad_units)
        T_init = _read_matrix(init) if init is not None else None
        if color_range is not None and not color_range > 0:
            raise ParameterError("--range must be positive")
    except (ParameterError, ValueError) as exc:
        _fail_input(str(exc))
    bar = StderrProgress(enabled=not quiet)
    with _guarded(bar), stdout_to_stderr():
        scan_geom = load(scan)
        cad_mesh = load_mesh(cad)
        if isinstance(scan_geom, Mesh):  # a scan delivered as a mesh: inspect its vertices
            scan_geom = PointCloud(scan_geom.vertices, None, None, str(scan))
        result = run_inspect(scan_geom, cad_mesh, config=config, T_init=T_init, seed=seed, on_progress=bar)
        if out is not None:
            bar("report", 0.97, f"writing reports to {out}")
            from .report import write_all

            summ = write_all(result, out, scan_path=str(scan), cad_path=str(cad), cad_mesh=cad_mesh, color_range=color_range)
        else:
            from .report.writers import summary

            summ = summary(result, scan_path=str(scan), cad_path=str(cad))
    if as_json:
        sys.stdout.write(json.dumps(summ, allow_nan=False) + "\n")
    else:
        _print_inspection(summ)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


@app.command("inspect-batch")
def inspect_batch(
    cad: Path = typer.Argument(..., help="Nominal CAD: STL, OBJ, OFF, PLY, GLB or STEP."),
    scans: list[Path] = typer.Argument(..., help="Scans of parts to inspect against CAD."),
    tolerance: float = typer.Option(..., "--tolerance", help="Symmetric band +/- T (CAD units)."),
    pass_pct: float = typer.Option(99.5, "--pass-pct", help="Pass when at least this % of points is within tolerance."),
    scan_units: Optional[str] = typer.Option(None, "--scan-units", help="mm, cm, m, inch, ft, um."),
    cad_units: Optional[str] = typer.Option(None, "--cad-units", help="mm, cm, m, inch, ft, um."),
    out: Optional[Path] = typer.Option(None, "--out", help="One report folder per scan here (named by the scan's file name)."),
    as_json: bool = typer.Option(False, "--json", help="Print exactly one JSON object on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Inspect many scans against one CAD (the same work as `inspect`, once per scan); a scan that
    cannot be read or fitted is reported and the rest still inspected (exit 1 then)."""
    from registration import InputError, Mesh, ParameterError, PointCloud, load, load_mesh
    from registration.deviation import Tolerance
    from registration.inspect import InspectConfig, inspect as run_inspect

    from ._stdout import stdout_to_stderr
    from .progress import StderrProgress
    from .report.writers import summary

    try:
        config = InspectConfig(Tolerance.symmetric(tolerance), pass_pct=pass_pct, scan_units=scan_units, cad_units=cad_units)
    except ParameterError as exc:
        _fail_input(str(exc))
    bar = StderrProgress(enabled=not quiet)
    rows: list[dict] = []
    used: set[str] = set()
    with _guarded(bar), stdout_to_stderr():
        cad_mesh = load_mesh(cad)
        for k, scan in enumerate(scans):
            sub = lambda st, f, m, k=k: bar(st, (k + f) / len(scans), f"[{k + 1}/{len(scans)}] {m}")  # noqa: E731
            try:
                g = load(scan)
                if isinstance(g, Mesh):
                    g = PointCloud(g.vertices, None, None, str(scan))
                r = run_inspect(g, cad_mesh, config=config, on_progress=sub)
            except InputError as exc:
                rows.append({"scan": str(scan), "status": "bad_input", "verdict": None, "reason": str(exc)})
                continue
            if out is not None:
                from .report import write_all

                summ = write_all(r, out / _unique_stem(scan, used), scan_path=str(scan), cad_path=str(cad), cad_mesh=cad_mesh)
            else:
                summ = summary(r, scan_path=str(scan), cad_path=str(cad))
            rows.append({"scan": str(scan), "status": r.status, "verdict": r.verdict, "reason": r.reason,
                         "within_tolerance_pct": None if r.stats is None else r.stats.within_tolerance_pct,
                         "files": summ.get("files")})
    ok = all(row["status"] == "ok" for row in rows)
    counts = {v: sum(row["verdict"] == v for row in rows) for v in ("pass", "fail")}
    counts["not_inspected"] = sum(row["status"] != "ok" for row in rows)
    result = {"status": "ok" if ok else "partial", "cad": str(cad), "tolerance": tolerance, "results": rows, "counts": counts}
    if as_json:
        sys.stdout.write(json.dumps(result, allow_nan=False) + "\n")
    else:
        for row in rows:
            head = (row["verdict"] or row["status"]).upper()
            typer.echo(f"{head:<10} {row['scan']}: {row['reason']}")
        typer.echo(f"{counts['pass']} pass, {counts['fail']} fail, {counts['not_inspected']} not inspected")
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


def _unique_stem(path: Path, used: set) -> str:
    """A report folder name from the scan's file name, never a path, unique within the batch."""
    stem = "".join(c if c.isalnum() or c in "._-" else "_" for c in path.stem).lstrip(".") or "scan"
    name, k = stem, 2
    while name in used:
        name, k = f"{stem}-{k}", k + 1
    used.add(name)
    return name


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


@app.command()
def stitch(
    scans: list[Path] = typer.Argument(..., help="Two or more partial scans of one object, same units (PLY, PCD, XYZ/PTS/CSV, NPY)."),
    out: Path = typer.Option(..., "--out", help="Write poses.json, merged.ply, fused.ply and summary.json here."),
    fuse: Fusion = typer.Option(Fusion.tsdf, "--fuse", help="Surface fusion of the posed scans."),
    voxel: Optional[float] = typer.Option(None, "--voxel", help="Global-stage voxel size in file units (default: from the point spacing)."),
    fusion_voxel: Optional[float] = typer.Option(None, "--fusion-voxel", help="TSDF voxel / Poisson resolution (default: 2x the point spacing)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random choices."),
    as_json: bool = typer.Option(False, "--json", help="Print exactly one JSON object on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Stitch SCANS into one model in the first scan's frame: pairwise + pose graph + multi-view ICP, then fusion.

    A scan that overlaps nothing, a duplicate or an unreadable file is reported and left out; the
    rest is still stitched (exit 1 when anything was left out)."""
    from dataclasses import replace

    from registration import AlignConfig, ParameterError, StitchConfig, stitch_files

    from ._stdout import stdout_to_stderr
    from .progress import StderrProgress
    from .stitch_out import write_stitch

    try:
        if len(scans) < 2:
            raise ParameterError("give at least two scans to stitch")
        base = StitchConfig()
        config = replace(base, align=replace(base.align, voxel_size=voxel) if voxel is not None else base.align,
                         fusion=fuse.value, fusion_voxel=fusion_voxel)
        if voxel is not None:
            AlignConfig(voxel_size=voxel)  # validates
        if out.exists() and not out.is_dir():
            raise ParameterError(f"--out {out} exists and is not a folder")
    except ParameterError as exc:
        _fail_input(str(exc))
    bar = StderrProgress(enabled=not quiet)
    with _guarded(bar), stdout_to_stderr():
        result = stitch_files([str(p) for p in scans], config=config, seed=seed, on_progress=bar)
        if not any(s.status != "unreadable" for s in result.scans):
            raise_input = "; ".join(f"{s.name}: {s.reason}" for s in result.scans)
            _fail_input(f"no scan could be read ({raise_input})")
        bar("write", 0.99, f"writing {out}")
        try:
            summ = write_stitch(result, out, inputs=[str(p) for p in scans], config=config)
        except OSError as exc:
            _fail_input(f"cannot write to {out}: {exc.strerror or exc}")
    for s in result.scans:
        if s.status != "placed":
            typer.echo(f"{s.status}: {s.name}: {s.reason}", err=True)
    if as_json:
        sys.stdout.write(json.dumps(summ, allow_nan=False) + "\n")
    else:
        _print_stitch(summ)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _print_stitch(s: dict) -> None:
    typer.echo(f"{s['status'].upper()}: {s['reason']}")
    for sc in s["scans"]:
        typer.echo(f"  {sc['name']:<28} {sc['status']:<10} {'' if sc['status'] == 'placed' else sc['reason']}")
    kept = [e for e in s["edges"] if e["status"] == "kept"]
    rej = [e for e in s["edges"] if e["status"] == "rejected"]
    typer.echo(f"edges: {len(kept)} kept, {len(rej)} rejected, {sum(e['status'] == 'failed' for e in s['edges'])} failed")
    for e in rej:
        typer.echo(f"  rejected {e['source']} -> {e['target']}: {e['reason']}")
    mv = s.get("multiview")
    if mv:
        typer.echo(f"multi-view ICP: {mv['pairs']} pairs, {mv['iterations']} it ({mv['reason']}), residual {mv['rmse_before']:.4g} -> {mv['rmse_after']:.4g}")
    if s.get("mesh_info") or s.get("files", {}).get("mesh"):
        typer.echo(f"mesh: {s['files']['mesh']}")
    for w in s["diagnostics"].get("warnings", []):
        typer.echo(f"note: {w}")
    t = s["timings"]
    typer.echo("time: " + "  ".join(f"{k[:-2]} {v:.2f}s" for k, v in t.items()))
    for k, v in (s.get("files") or {}).items():
        typer.echo(f"{k}: {v}")


def _url_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "") else (f"[{host}]" if ":" in host else host)


@app.command()
def serve(
    demo: bool = typer.Option(False, "--demo", help="Load the bundled samples: a scan and its CAD (inspected), and two scans to stitch."),
    host: str = typer.Option("127.0.0.1", "--host", help="Interface to bind (loopback unless you say otherwise)."),
    port: int = typer.Option(8080, "--port", help="Web UI port."),
    api_port: int = typer.Option(8000, "--api-port", help="REST API port."),
    max_upload_mb: float = typer.Option(512.0, "--max-upload-mb", help="Largest file accepted from the browser or the API."),
    token: Optional[str] = typer.Option(None, "--token", help="API token (or $SCANQC_API_TOKEN); required when --host is not loopback."),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir", help="API jobs database and files (default: ~/.local/share/scanqc)."),
) -> None:
    """Start the web UI (viser) and the REST API in one process; prints both URLs."""
    from .serve import PortBusy, check_port, start_api, start_ui, wait_forever

    try:
        if port == api_port:
            raise PortBusy("--port and --api-port must differ")
        if not 0 < max_upload_mb <= 1_000_000:
            raise PortBusy("--max-upload-mb must be in (0, 1000000]")
        check_port(host, port, "UI")
        check_port(host, api_port, "API")
        api = start_api(host, api_port, max_upload_mb=max_upload_mb, host=host, token=token,
                        data_dir=None if data_dir is None else str(data_dir))
        ui_server, _ = start_ui(host, port, demo=demo, max_upload_mb=max_upload_mb)
    except (PortBusy, ValueError, OSError) as exc:
        _fail_input(str(exc))
    typer.echo(f"ScanQC UI:  http://{_url_host(host)}:{port}")
    typer.echo(f"ScanQC API: http://{_url_host(host)}:{api_port}/docs")
    sys.stdout.flush()
    wait_forever()
    ui_server.stop()
    api.should_exit = True


@app.command()
def api(
    host: str = typer.Option("127.0.0.1", "--host", help="Interface to bind (loopback unless you say otherwise)."),
    port: int = typer.Option(8000, "--port", help="REST API port."),
    max_upload_mb: float = typer.Option(512.0, "--max-upload-mb", help="Largest upload accepted."),
    token: Optional[str] = typer.Option(None, "--token", help="API token (or $SCANQC_API_TOKEN); required when --host is not loopback."),
    data_dir: Optional[Path] = typer.Option(None, "--data-dir", help="Jobs database and files (default: ~/.local/share/scanqc)."),
) -> None:
    """Start the REST API alone (OpenAPI docs at /docs)."""
    from .serve import PortBusy, check_port, start_api, wait_forever

    try:
        check_port(host, port, "API")
        server = start_api(host, port, max_upload_mb=max_upload_mb, host=host, token=token,
                           data_dir=None if data_dir is None else str(data_dir))
    except (PortBusy, ValueError, OSError) as exc:
        _fail_input(str(exc))
    typer.echo(f"ScanQC API: http://{_url_host(host)}:{port}/docs")
    sys.stdout.flush()
    wait_forever()
    server.should_exit = True


def main() -> None:
    """Console-script entry point: typer's usage errors exit 2; nothing escapes as a traceback."""
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
