"""`scanqc inspect SCAN CAD` and `scanqc inspect-batch CAD SCAN...`: the same inspection, once or
once per scan, from the same request model."""

from __future__ import annotations

from inspect import Parameter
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
    read_init,
    request,
    running,
    split,
    takes,
)
from scanqc.app.requests import InspectOptions, InspectRequest

CAD_HELP = "Nominal CAD: STL, OBJ, OFF, PLY, GLB or STEP."
R = InspectOptions
PLAN = (
    opt(
        "plan",
        Path | None,
        None,
        help="An inspection plan (scanqc plan create): its CAD and options; the results are kept in --db.",
    ),
    opt(
        "db",
        Path | None,
        None,
        help="With --plan: keep the results here (SQLite; default: scanqc-results beside the plan).",
    ),
)


def _optional(name: str, help: str):
    from inspect import Parameter

    return Parameter(name, Parameter.KEYWORD_ONLY, default=typer.Argument(None, help=help), annotation=Path | None)


def _given(options: dict) -> dict:
    """The options set on the command line (those that differ from the model's defaults)."""
    return {k: v for k, v in options.items() if v != R.model_fields[k].default}


def _plan(path: Path):
    from scanqc.app.production.plan import read_plan
    from scanqc.app.requests import RequestError

    try:
        return read_plan(path)
    except RequestError as exc:
        fail_input(str(exc))


@takes(
    R,
    before=(
        arg(
            "scan",
            Path,
            "Scan of the part (points: PLY, PCD, XYZ/PTS/CSV, NPY, LAS/LAZ, E57, PTX; or a mesh, as its vertices).",
        ),
        _optional("cad", CAD_HELP + " Not with --plan (the plan names it)."),
    ),
    after=(
        opt("init", Path | None, None, help="Known 4x4 T_cad_scan (text or JSON): skips the global stage."),
        opt(
            "out",
            Path | None,
            None,
            help="Write deviations.csv, deviation.ply, summary.json, report.html, report.pdf here.",
        ),
        *PLAN,
        *TERMINAL,
    ),
)
def inspect(**kw) -> None:
    """Inspect SCAN against CAD (or by --plan): best fit, signed deviation per point, verdict and report."""
    from scanqc.app.tasks import inspect_files

    options, rest = split(R, kw)
    if rest["plan"] is not None:
        return _inspect_by_plan(options, rest)
    if rest["cad"] is None:
        fail_input("give the CAD after the scan (or --plan PLAN)")
    req = request(InspectRequest, **options, init=read_init(rest["init"]))
    with running(rest["quiet"]) as bar:
        result, summ = inspect_files(req, rest["scan"], rest["cad"], out=rest["out"], on_progress=bar)
    emit(summ, rest["as_json"], _print_inspection)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _inspect_by_plan(options: dict, rest: dict) -> None:
    from scanqc.app.production.run import inspect_part

    plan = _plan(rest["plan"])
    if rest["cad"] is not None or rest["init"] is not None:
        fail_input(
            f"{rest['cad'] or '--init'}: the plan {plan.name!r} names the CAD and how to align; give only the scan"
        )
    with running(rest["quiet"]) as bar:
        result, summ, _ = inspect_part(
            plan, rest["plan"], rest["scan"], given=_given(options), db=rest["db"], out=rest["out"], on_progress=bar
        )
    emit(summ, rest["as_json"], _print_inspection)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


ENGINE = (
    opt(
        "engine",
        str,
        "local",
        "--engine",
        help="Where the parts run: local (here, one after the other) or ray (one task per scan on a Ray cluster).",
    ),
    opt(
        "ray_address",
        str | None,
        None,
        "--ray-address",
        help="With --engine ray: an existing cluster (auto, "
        "ray://host:port); default: a local one started for the run.",
    ),
)


@takes(
    R,
    before=(
        arg("cad", Path, CAD_HELP + " With --plan: the first scan (the plan names the CAD)."),
        Parameter(
            "scans",
            Parameter.KEYWORD_ONLY,
            default=typer.Argument(None, help="Scans of parts to inspect against CAD."),
            annotation=list[Path] | None,
        ),
    ),
    after=(
        opt("out", Path | None, None, help="One report folder per scan here (named by the scan's file name)."),
        *PLAN,
        *ENGINE,
        *TERMINAL,
    ),
)
def inspect_batch(**kw) -> None:
    """Inspect many scans against one CAD, or by --plan (the same work as `inspect`, once per scan), here or
    on a Ray cluster; a scan that cannot be read or fitted is reported and the rest still inspected (exit 1 then)."""
    from scanqc.app.production.engines import ENGINES, PartJob, run_local, run_ray

    options, rest = split(R, kw)
    if rest["engine"] not in ENGINES:
        fail_input(f"--engine must be one of {', '.join(ENGINES)}, got {rest['engine']!r}")
    plan, req, cad = _batch_request(options, rest)
    used: set = set()
    jobs = [
        PartJob(
            k,
            str(scan),
            str(cad),
            req.model_dump(),
            None if rest["out"] is None else str(rest["out"] / _unique_stem(scan, used)),
            plan is not None,
        )
        for k, scan in enumerate(rest["scans"])
    ]
    with running(rest["quiet"]) as bar:
        from scanqc.registration import load_mesh

        load_mesh(cad)  # an unreadable CAD stops the batch before any part runs
        rows, info = (
            run_ray(jobs, bar, address=rest["ray_address"]) if rest["engine"] == "ray" else run_local(jobs, bar)
        )
        if plan is not None:
            from scanqc.app.production.run import store_rows

            store_rows(plan, rest["plan"], rest["db"], rows)
    ok = all(row["status"] == "ok" for row in rows)
    counts = {v: sum(row["verdict"] == v for row in rows) for v in ("pass", "fail")}
    counts["not_inspected"] = sum(row["status"] != "ok" for row in rows)
    for row in rows:
        row.pop("characteristics", None)
    result = {
        "status": "ok" if ok else "partial",
        "cad": str(cad),
        "tolerance": req.tolerance,
        "request": req.model_dump(),
        **info,
        "parts": rows,
        "results": rows,
        "counts": counts,
    }
    if plan is not None:
        result["plan"] = {"name": plan.name, "version": plan.version}
    emit(result, rest["as_json"], _print_batch)
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


def _batch_request(options: dict, rest: dict):
    """(plan or None, the request every part runs, the CAD path); with a plan its first positional is a scan."""
    if rest["plan"] is None:
        if not rest["scans"]:
            fail_input("give the CAD and one or more scans (or --plan PLAN and the scans)")
        return None, request(InspectRequest, **options), rest["cad"]
    from scanqc.app.production.run import plan_request
    from scanqc.app.requests import RequestError

    plan = _plan(rest["plan"])
    rest["scans"] = [rest["cad"], *(rest["scans"] or [])]
    try:
        return plan, plan_request(plan, _given(options)), plan.cad_path(rest["plan"])
    except RequestError as exc:
        fail_input(str(exc))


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
        typer.echo(
            f"within {st['within_tolerance_pct']:.2f}%  above {st['above_pct']:.2f}%  below {st['below_pct']:.2f}%"
        )
    for i, r in enumerate(s["regions"][:5]):
        c = ", ".join(f"{v:.4g}" for v in r["center"])
        typer.echo(f"region {i + 1}: {r['kind']} at ({c}), {r['n_points']} points, max {r['max_deviation']:+.4g}")
    t = s["timings"]
    for what, rows in (("GD&T", s.get("gdt", [])), ("sizes", s.get("dimensions", []))):
        if rows:
            counts = {v: sum(r["verdict"] == v for r in rows) for v in ("pass", "fail", "not proven", "not evaluated")}
            bad = ", ".join(r["name"] for r in rows if r["verdict"] == "fail")
            typer.echo(
                f"{what}: "
                + ", ".join(f"{n} {v}" for v, n in counts.items() if n)
                + (f" (failing: {bad})" if bad else "")
            )
    typer.echo(
        f"time: align {t['align_s']:.2f}s  fit {t['fit_s']:.2f}s  deviation {t['deviation_s']:.2f}s"
        + (f"  features {t['features_s']:.2f}s" if t.get("features_s") else "")
        + f"  total {t['total_s']:.2f}s"
    )
    for k, v in (s.get("files") or {}).items():
        typer.echo(f"{k}: {v}")
