"""Inspection plans over HTTP: POST /api/plans (the plan file and its CAD), GET /api/plans[/{id}],
GET /api/plans/{id}/results (every kept inspection: parts and characteristics in part order) and
GET /api/plans/{id}/trends (the SPC of ``scanqc trends``). An inspection names a plan by its id
(the ``plan`` field of POST /api/inspections); its results are kept under the API's data folder."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

from fastapi import APIRouter, Depends, File, HTTPException, UploadFile

from scanqc.app.api.context import Context, ctx, known_fields, save_upload
from scanqc.app.production.plan import Plan, _parse
from scanqc.app.requests import problem

router = APIRouter(tags=["plans"])
MAX_PLAN_BYTES = 256 * 1024


def plans_dir(c: Context) -> Path:
    d = Path(c.store.dir) / "plans"
    d.mkdir(parents=True, exist_ok=True)
    return d


def results_dir(c: Context) -> Path:
    return Path(c.store.dir) / "results"


def plan_file(c: Context, plan_id: str) -> Path:
    """The stored plan.json of ``plan_id``; 404 for an unknown (or malformed) id."""
    if not (len(plan_id) == 12 and all(ch in "0123456789abcdef" for ch in plan_id)):
        raise HTTPException(404, f"no plan {plan_id}")
    p = plans_dir(c) / plan_id / "plan.json"
    if not p.is_file():
        raise HTTPException(404, f"no plan {plan_id}")
    return p


def _info(plan_id: str, plan: Plan) -> dict:
    return {"id": plan_id, "name": plan.name, "version": plan.version, "options": plan.options.model_dump(mode="json")}


@router.post(
    "/api/plans", status_code=201, operation_id="create_plan", dependencies=[Depends(known_fields(None, "plan", "cad"))]
)
async def create_plan(
    plan: UploadFile = File(..., description="The plan (JSON or YAML): name, version, options."),
    cad: UploadFile = File(..., description="The plan's CAD (its `cad` field is replaced by this file)."),
    c: Context = Depends(ctx),
) -> dict:
    """Store a plan with its CAD; 422 naming every bad field."""
    raw = await plan.read(MAX_PLAN_BYTES + 1)
    if len(raw) > MAX_PLAN_BYTES:
        raise HTTPException(413, f"plan larger than {MAX_PLAN_BYTES // 1024} KB")
    try:
        data = _parse(raw.decode("utf-8", errors="replace"), Path(plan.filename or "plan.json").suffix.lower())
    except ValueError as exc:
        raise HTTPException(422, f"not a plan ({exc})") from None
    if not isinstance(data, dict):
        raise HTTPException(422, "a plan is an object with name, version, options")
    plan_id = uuid.uuid4().hex[:12]
    d = plans_dir(c) / plan_id
    d.mkdir()
    try:
        cad_path = await save_upload(c, cad, d, "cad", c.mesh_exts, "cad")
        from pydantic import ValidationError

        try:
            p = Plan(**{**data, "cad": cad_path.name})
        except ValidationError as exc:
            raise HTTPException(422, problem(exc.errors())) from None
    except BaseException:
        import shutil

        shutil.rmtree(d, ignore_errors=True)
        raise
    (d / "plan.json").write_text(json.dumps(p.model_dump(mode="json"), indent=1))
    return _info(plan_id, p)


@router.get("/api/plans", operation_id="list_plans")
def list_plans(c: Context = Depends(ctx)) -> dict:
    out = []
    for d in sorted(plans_dir(c).iterdir()):
        if (d / "plan.json").is_file():
            out.append(_info(d.name, Plan(**json.loads((d / "plan.json").read_text()))))
    return {"plans": out}


@router.get("/api/plans/{plan_id}", operation_id="get_plan")
def get_plan(plan_id: str, c: Context = Depends(ctx)) -> dict:
    return _info(plan_id, Plan(**json.loads(plan_file(c, plan_id).read_text())))


@router.get("/api/plans/{plan_id}/results", operation_id="plan_results")
def plan_results(plan_id: str, c: Context = Depends(ctx)) -> dict:
    """Every kept inspection of the plan: ``parts`` (part, scan, time, status, verdict, plan version) and
    ``characteristics`` ({name: {values (one per part, null where not measured), lsl, usl, resolution}})."""
    plan = Plan(**json.loads(plan_file(c, plan_id).read_text()))
    parts, series = _store(c).series(plan.name)
    clean = {k: {**v, "values": [None if x != x else x for x in v["values"]]} for k, v in series.items()}
    return {"plan": _info(plan_id, plan), "parts": parts, "characteristics": clean}


@router.get("/api/plans/{plan_id}/trends", operation_id="plan_trends")
def plan_trends(plan_id: str, c: Context = Depends(ctx)) -> dict:
    """The SPC of ``scanqc trends`` (JSON): 404 while the plan has no results."""
    from scanqc.app.production.trends import trends
    from scanqc.app.requests import RequestError

    plan = Plan(**json.loads(plan_file(c, plan_id).read_text()))
    store = _store(c)
    try:
        return trends(store, plan.name)
    except RequestError as exc:
        raise HTTPException(404, str(exc)) from None


def _store(c: Context):
    """The plans' results store; 503 (the server's own file, not the request, is at fault) when it is damaged,
    saying what is wrong with it and not where the server keeps it."""
    from scanqc.app.production.store import ResultStore
    from scanqc.registration.errors import InputError

    try:
        return ResultStore(results_dir(c))
    except InputError as exc:
        raise HTTPException(503, f"the server's results store cannot be read: {exc.reason}") from None
