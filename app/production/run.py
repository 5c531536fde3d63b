"""Running a plan on a part: the plan's request, the shared inspection task, its characteristics
stored. The CLI (``inspect --plan``, ``inspect-batch --plan``) and any other front end use this."""

from __future__ import annotations

from pathlib import Path

from scanqc.app.production.characteristics import characteristics
from scanqc.app.production.plan import Plan
from scanqc.app.production.store import ResultStore
from scanqc.app.requests import REPORT_FIELDS, InspectRequest, RequestError

# what a person may still give beside a plan: the part's identification and the outputs
PER_PART = frozenset(REPORT_FIELDS) | {"csv", "seed"}


def plan_request(plan: Plan, given: dict) -> InspectRequest:
    """The plan's inspection request with this part's identification; an option the plan fixes is refused."""
    fixed = sorted(k for k in given if k not in PER_PART)
    if fixed:
        raise RequestError(
            f"{', '.join('--' + k.replace('_', '-') for k in fixed)}: set by the plan {plan.name!r}; "
            "edit the plan (and its version) instead"
        )
    return InspectRequest(**{**plan.options.model_dump(), **given})


def default_db(plan_file: Path) -> Path:
    return Path(plan_file).resolve().parent / "scanqc-results"


def inspect_part(
    plan: Plan,
    plan_file: Path,
    scan: Path,
    *,
    given: dict,
    db: Path | None,
    out: Path | None,
    cad_mesh=None,
    on_progress=lambda *a: None,
) -> tuple[object, dict, int]:
    """Inspect ``scan`` by the plan and keep its results; (result, summary, stored row id)."""
    from scanqc.app.tasks import inspect_files

    req = plan_request(plan, given)
    cad = plan.cad_path(plan_file)
    from scanqc.app.outputs import writable_dir
    from scanqc.app.production.characteristics import named
    from scanqc.app.tasks import repaired_cad, report_inspection
    from scanqc.registration import load_mesh

    if out is not None:
        writable_dir(out, create=False)  # before the work, as for any inspection
    mesh, repair = repaired_cad(cad_mesh if cad_mesh is not None else load_mesh(cad), req, on_progress)
    result, summ = inspect_files(
        req.model_copy(update={"repair_cad": False}), scan, cad, out=None, cad_mesh=mesh, on_progress=on_progress
    )
    extra, callouts = named(plan, result)
    if out is not None or repair:  # the report, with the plan's callouts on it (and what --repair-cad did)
        summ = report_inspection(
            result,
            req,
            mesh,
            out=out,
            scan_name=Path(scan).name,
            cad_name=Path(cad).name,
            callouts=callouts,
            on_progress=on_progress,
            cad_repair=repair,
        )
    part = req.part or Path(scan).stem
    store = ResultStore(db or default_db(plan_file))
    row = store.add(
        plan=plan,
        part=part,
        scan=str(scan),
        status=result.status,
        verdict=result.verdict,
        reason=result.reason,
        chars=characteristics(result, summ, mesh.vertices) + extra,
        summary=None,
    )
    summ["plan"] = {"name": plan.name, "version": plan.version, "db": str(store.path), "part": part, "row": row}
    return result, summ, row


def store_rows(plan: Plan, plan_file: Path, db: Path | None, rows: list[dict]) -> Path:
    """Keep a batch's parts (rows of :func:`scanqc.app.production.engines.part_outcome`) in part order."""
    from scanqc.app.production.characteristics import Characteristic

    store = ResultStore(db or default_db(plan_file))
    for row in rows:
        chars = [Characteristic(**c) for c in row.get("characteristics") or []]
        store.add(
            plan=plan,
            part=Path(row["scan"]).stem,
            scan=row["scan"],
            status=row["status"],
            verdict=row["verdict"],
            reason=row["reason"],
            chars=chars,
        )
    return store.path
