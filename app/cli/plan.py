"""`scanqc plan create CAD ... -o plan.json` and `scanqc trends --db DIR --plan NAME --out OUT`."""

from __future__ import annotations

from pathlib import Path

import typer

from scanqc.app.cli.common import EXIT_OK, TERMINAL, arg, emit, fail_input, opt, request, running, split, takes
from scanqc.app.requests import InspectOptions

plan_app = typer.Typer(no_args_is_help=True, help="Inspection plans: what is inspected on every part of a line.")


@takes(
    InspectOptions,
    before=(
        arg(
            "cad",
            Path,
            "The nominal (STEP with PMI for features and GD&T, or a mesh); the plan stores its path relative to the "
            "plan file.",
        ),
    ),
    after=(
        opt("output", Path, ..., "--output", "-o", help="The plan file to write (.json, or .yaml / .yml)."),
        opt("name", str | None, None, "--name", help="The plan's name (default: the CAD's file name)."),
        opt("version", int, 1, "--version", help="The plan's version (raise it when the plan changes)."),
        *TERMINAL,
    ),
)
def create(**kw) -> None:
    """Write a plan: the CAD and the options of `scanqc inspect` (checked now, as every inspection will use them)."""
    import os

    from scanqc.app.production.plan import Plan, write_plan

    options, rest = split(InspectOptions, kw)
    opts = request(InspectOptions, **options)
    cad, out = Path(rest["cad"]), Path(rest["output"])
    if not cad.is_file():
        fail_input(f"{cad}: file does not exist")
    with running(True):
        from scanqc.registration import load_mesh

        load_mesh(cad)  # a plan whose CAD cannot be read would fail on every part
    rel = os.path.relpath(cad.resolve(), out.resolve().parent)
    from pydantic import ValidationError

    try:
        plan = Plan(name=rest["name"] or cad.stem, version=rest["version"], cad=rel, options=opts)
    except ValidationError as exc:
        from scanqc.app.requests import problem

        fail_input(problem(exc.errors()))
    try:
        write_plan(plan, out)
    except OSError as exc:
        fail_input(f"{out}: cannot write ({exc.strerror or exc})")
    emit(
        {
            "plan": str(out),
            "name": plan.name,
            "version": plan.version,
            "cad": plan.cad,
            "options": plan.options.model_dump(mode="json"),
        },
        rest["as_json"],
        lambda d: typer.echo(f"plan {d['name']} -> {d['plan']}"),
    )
    raise typer.Exit(EXIT_OK)


plan_app.command()(create)


def trends(
    db: Path = typer.Option(..., "--db", help="The results folder (inspect --plan ... --db DIR)."),
    plan: str = typer.Option(..., "--plan", help="The plan's name."),
    out: Path | None = typer.Option(None, "--out", help="Write trends.html (interactive) and trends.pdf here."),
    as_json: bool = typer.Option(False, "--json", help="Print exactly one JSON object on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """SPC of a plan's characteristics over its parts: values in part order, mean, sigma, Cp, Cpk,
    individuals / moving-range control limits and Nelson-rule alarms."""
    from scanqc.app.production.store import ResultStore
    from scanqc.app.production.trends import trends as compute
    from scanqc.app.production.trends import write_trends

    if not (Path(db) / "results.sqlite").is_file():
        fail_input(f"{db}: no results here (results.sqlite is made by inspect --plan ... --db {db})")
    with running(quiet):
        t = compute(ResultStore(db), plan)
        if out is not None:
            t["files"] = write_trends(t, out)
    emit(t, as_json, _print_trends)
    raise typer.Exit(EXIT_OK)


def _print_trends(t: dict) -> None:
    typer.echo(f"plan {t['plan']}: {len(t['parts'])} parts, {len(t['characteristics'])} characteristics")
    for c in t["characteristics"]:
        if c["alarms"]:
            rules = ", ".join(sorted({a["rule"] for a in c["alarms"]}))
            typer.echo(f"  ALARM {c['name']}: {rules}")
    for k, v in (t.get("files") or {}).items():
        typer.echo(f"{k}: {v}")
