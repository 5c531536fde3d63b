"""`scanqc inspect SCAN CAD` and `scanqc inspect-batch CAD SCAN...`: the same inspection, once or
once per scan, from the same request model."""

from __future__ import annotations

from inspect import Parameter
from pathlib import Path
from typing import Optional

import typer

from ..requests import InspectOptions, InspectRequest
from .common import EXIT_FAILED, EXIT_OK, TERMINAL, arg, emit, fail_input, opt, read_init, request, running, split, takes

CAD_HELP = "Nominal CAD: STL, OBJ, OFF, PLY, GLB or STEP."
R = InspectOptions
PLAN = (opt("plan", Optional[Path], None, help="An inspection plan (scanqc plan create): its CAD and options; the "
            "results are kept in --db."),
        opt("db", Optional[Path], None, help="With --plan: keep the results here (SQLite; default: scanqc-results "
            "beside the plan)."))


def _optional(name: str, help: str):
    from inspect import Parameter

    return Parameter(name, Parameter.KEYWORD_ONLY, default=typer.Argument(None, help=help), annotation=Optional[Path])


def _given(options: dict) -> dict:
    """The options set on the command line (those that differ from the model's defaults)."""
    return {k: v for k, v in options.items() if v != R.model_fields[k].default}


def _plan(path: Path):
    from ..production.plan import read_plan
    from ..requests import RequestError

    try:
        return read_plan(path)
    except RequestError as exc:
        fail_input(str(exc))


@takes(R, before=(
    arg("scan", Path, "Scan of the part (points: PLY, PCD, XYZ/PTS/CSV, NPY, LAS/LAZ, E57, PTX; or a mesh, as its vertices)."),
    _optional("cad", CAD_HELP + " Not with --plan (the plan names it)."),
), after=(
    opt("init", Optional[Path], None, help="Known 4x4 T_cad_scan (text or JSON): skips the global stage."),
    opt("out", Optional[Path], None, help="Write deviations.csv, deviation.ply, summary.json, report.html, report.pdf here."),
    *PLAN,
    *TERMINAL,
))
def inspect(**kw) -> None:
    """Inspect SCAN against CAD (or by --plan): best fit, signed deviation per point, verdict and report."""
    from ..tasks import inspect_files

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
    from ..production.run import inspect_part

    plan = _plan(rest["plan"])
    if rest["cad"] is not None or rest["init"] is not None:
        fail_input(f"{rest['cad'] or '--init'}: the plan {plan.name!r} names the CAD and how to align; give only the scan")
    with running(rest["quiet"]) as bar:
        result, summ, _ = inspect_part(plan, rest["plan"], rest["scan"], given=_given(options), db=rest["db"], out=rest["out"],
                                       on_progress=bar)
    emit(summ, rest["as_json"], _print_inspection)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


@takes(R, before=(
    arg("cad", Path, CAD_HELP + " With --plan: the first scan (the plan names the CAD)."),
    Parameter("scans", Parameter.KEYWORD_ONLY, default=typer.Argument(None, help="Scans of parts to inspect against CAD."),
              annotation=Optional[list[Path]]),
), after=(
    opt("out", Optional[Path], None, help="One report folder per scan here (named by the scan's file name)."),
    *PLAN,
    *TERMINAL,
))
def inspect_batch(**kw) -> None:
    """Inspect many scans against one CAD, or by --plan (the same work as `inspect`, once per scan); a
    scan that cannot be read or fitted is reported and the rest still inspected (exit 1 then)."""
    from registration import load_mesh

    options, rest = split(R, kw)
    if rest["plan"] is not None:
        plan = _plan(rest["plan"])
        rest["scans"], cad = [rest["cad"], *(rest["scans"] or [])], plan.cad_path(rest["plan"])
        from ..production.run import plan_request
        from ..requests import RequestError

        try:
            req = plan_request(plan, _given(options))
        except RequestError as exc:
            fail_input(str(exc))
        rest["_plan"] = plan
    else:
        if not rest["scans"]:
            fail_input("give the CAD and one or more scans (or --plan PLAN and the scans)")
        req, cad = request(InspectRequest, **options), rest["cad"]
    with running(rest["quiet"]) as bar:
        mesh = load_mesh(cad)
        rows = [_batch_row(req, scan, rest, mesh, k, bar, cad, _given(options)) for k, scan in enumerate(rest["scans"])]
    ok = all(row["status"] == "ok" for row in rows)
    counts = {v: sum(row["verdict"] == v for row in rows) for v in ("pass", "fail")}
    counts["not_inspected"] = sum(row["status"] != "ok" for row in rows)
    result = {"status": "ok" if ok else "partial", "cad": str(cad), "tolerance": req.tolerance,
              "request": req.model_dump(), "results": rows, "counts": counts}
    if "_plan" in rest:
        result["plan"] = {"name": rest["_plan"].name, "version": rest["_plan"].version}
    emit(result, rest["as_json"], _print_batch)
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


def _batch_row(req, scan: Path, rest: dict, mesh, k: int, bar, cad: Path, given: dict) -> dict:
    """One part of a batch: inspected (and its reports written, its results kept by a plan), or
    reported as bad input."""
    from registration import InputError

    from ..tasks import inspect_files

    n, used = len(rest["scans"]), rest.setdefault("_used", set())
    folder = None if rest["out"] is None else rest["out"] / _unique_stem(scan, used)
    say = lambda st, f, m: bar(st, (k + f) / n, f"[{k + 1}/{n}] {m}")  # noqa: E731
    try:
        if "_plan" in rest:
            from ..production.run import inspect_part

            r, summ, _ = inspect_part(rest["_plan"], rest["plan"], scan, given=given, db=rest["db"], out=folder, cad_mesh=mesh,
                                      on_progress=say)
        else:
            r, summ = inspect_files(req, scan, cad, out=folder, cad_mesh=mesh, on_progress=say)
    except InputError as exc:
        return {"scan": str(scan), "status": "bad_input", "verdict": None, "reason": str(exc)}
    return {"scan": str(scan), "status": r.status, "verdict": r.verdict, "reason": r.reason,
            "within_tolerance_pct": None if r.stats is None else r.stats.within_tolerance_pct, "files": summ.get("files")}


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
        typer.echo(f"within {st['within_tolerance_pct']:.2f}%  above {st['above_pct']:.2f}%  below {st['below_pct']:.2f}%")
    for i, r in enumerate(s["regions"][:5]):
        c = ", ".join(f"{v:.4g}" for v in r["center"])
        typer.echo(f"region {i + 1}: {r['kind']} at ({c}), {r['n_points']} points, max {r['max_deviation']:+.4g}")
    t = s["timings"]
    for what, rows in (("GD&T", s.get("gdt", [])), ("sizes", s.get("dimensions", []))):
        if rows:
            counts = {v: sum(r["verdict"] == v for r in rows) for v in ("pass", "fail", "not proven", "not evaluated")}
            bad = ", ".join(r["name"] for r in rows if r["verdict"] == "fail")
            typer.echo(f"{what}: " + ", ".join(f"{n} {v}" for v, n in counts.items() if n) + (f" (failing: {bad})" if bad else ""))
    typer.echo(f"time: align {t['align_s']:.2f}s  fit {t['fit_s']:.2f}s  deviation {t['deviation_s']:.2f}s"
               + (f"  features {t['features_s']:.2f}s" if t.get("features_s") else "") + f"  total {t['total_s']:.2f}s")
    for k, v in (s.get("files") or {}).items():
        typer.echo(f"{k}: {v}")
