"""POST /api/inspections and POST /api/batches (one inspection job per scan), with the inspection
job routes."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, HTTPException, UploadFile
from pydantic import Field, model_validator

from scanqc.app.api.context import (
    Context,
    ctx,
    init_matrix,
    known_fields,
    launch,
    request_model,
    save_upload,
    upload_name,
)
from scanqc.app.api.jobroutes import add_job_routes
from scanqc.app.api.models import Batch, BatchCreated, Created, InspectionJob
from scanqc.app.requests import InspectOptions, InspectRequest

FILES = {
    "report.pdf": "application/pdf",
    "report.html": "text/html",
    "deviations.csv": "text/csv",
    "deviation.ply": "application/octet-stream",
    "summary.json": "application/json",
}

router = APIRouter(tags=["inspections"])


class InspectForm(InspectOptions):
    """The inspection's form: the options of `scanqc inspect`, or a plan's id (`scanqc inspect --plan`)."""

    plan: str | None = Field(
        None,
        description="A plan's id (POST /api/plans): its CAD and options; the "
        "results are kept with the plan. Then only the scan is uploaded, and only the "
        "part's identification (part, operator, instrument, drawing_revision) may be given.",
    )

    @model_validator(mode="after")
    def _check(self):  # replaces InspectOptions' check: with a plan the plan's options are checked (in _by_plan)
        if self.plan is None:
            InspectOptions(**self.model_dump(exclude={"plan"}))
        return self


@router.post(
    "/api/inspections",
    status_code=202,
    response_model=Created,
    operation_id="create_inspection",
    dependencies=[Depends(known_fields(InspectForm, "scan", "cad", "init"))],
)
async def create_inspection(
    options: Annotated[InspectForm, Form()],
    scan: UploadFile = File(...),
    cad: UploadFile | None = File(None, description="The nominal (not with a plan: the plan has it)."),
    init: UploadFile | None = File(None, description="Known 4x4 T_cad_scan (text or JSON): skips the global stage."),
    c: Context = Depends(ctx),
) -> dict:
    """Inspect a scan against its CAD (the options of `scanqc inspect`), or by a plan."""
    from scanqc.app.api.workers import run_inspection

    if options.plan is not None:
        return await _by_plan(options, scan, cad, init, c)
    if cad is None:
        raise HTTPException(422, "cad: an upload is required (or a plan)")
    req = request_model(
        InspectRequest, InspectOptions(**options.model_dump(exclude={"plan"})), init=await init_matrix(init)
    )
    params = {"request": req.model_dump(), "scan_name": upload_name(scan, "scan"), "cad_name": upload_name(cad, "cad")}
    return await launch(
        c,
        "inspection",
        params,
        [(scan, "scan", c.point_exts, "scan"), (cad, "cad", c.mesh_exts, "cad")],
        run_inspection,
    )


def plan_params(options: InspectForm, c: Context) -> dict:
    """A job's parameters from the plan the form names (its request, CAD name, files); 422 when the form
    sets what the plan fixes, 404 for an unknown plan. One place for inspections and batches."""
    from scanqc.app.api.plans import plan_file, results_dir
    from scanqc.app.production.plan import read_plan
    from scanqc.app.production.run import plan_request
    from scanqc.app.requests import RequestError

    path = plan_file(c, options.plan)
    given = {
        k: v for k, v in options.model_dump(exclude={"plan"}).items() if v != InspectOptions.model_fields[k].default
    }
    try:
        plan = read_plan(path)
        req = plan_request(plan, given)
    except RequestError as exc:
        raise HTTPException(422, str(exc)) from None
    return {
        "request": req.model_dump(),
        "cad_name": Path(plan.cad).name,
        "plan": {"file": str(path), "db": str(results_dir(c)), "given": given},
    }


async def _by_plan(options: InspectForm, scan, cad, init, c: Context) -> dict:
    from scanqc.app.api.workers import run_inspection

    if cad is not None or init is not None:
        raise HTTPException(422, "plan: the plan has the CAD and the alignment; upload only the scan")
    params = {**plan_params(options, c), "scan_name": upload_name(scan, "scan")}
    return await launch(c, "inspection", params, [(scan, "scan", c.point_exts, "scan")], run_inspection)


add_job_routes(router, "inspection", "inspections", InspectionJob, FILES)


@router.post(
    "/api/batches",
    status_code=202,
    response_model=BatchCreated,
    operation_id="create_batch",
    dependencies=[Depends(known_fields(InspectForm, "scans", "cad"))],
)
async def create_batch(
    options: Annotated[InspectForm, Form()],
    scans: list[UploadFile] = File(...),
    cad: UploadFile | None = File(None, description="The nominal (not with a plan: the plan has it)."),
    c: Context = Depends(ctx),
) -> dict:
    """Many scans against one CAD, or by a plan: one inspection job per scan (the same jobs and options
    as /api/inspections). Every upload is checked before any job is queued."""
    from scanqc.app.api.jobs import QueueFull
    from scanqc.app.api.workers import run_inspection

    base, plan = await _batch_base(options, cad, c)
    if not scans:
        raise HTTPException(422, "give at least one scan")
    if c.store.pending() + len(scans) > c.store.max_pending:
        raise HTTPException(429, f"{len(scans)} jobs would exceed the queue of {c.store.max_pending}; try again later")
    batch_id = c.store.create("batch", {"jobs": []}, status="done")  # a batch runs nothing itself
    staged: list[str] = []
    try:
        bdir = c.store.job_dir(batch_id)
        cad_path = None if plan else await save_upload(c, cad, bdir, "cad", c.mesh_exts, "cad")
        jobs = []
        for k, up in enumerate(scans):
            params = {**base, "batch": batch_id, "scan_name": upload_name(up, f"scan{k}")}
            job_id = c.store.create("inspection", params)
            staged.append(job_id)
            d = c.store.job_dir(job_id)
            paths = [str(await save_upload(c, up, d, "scan", c.point_exts, f"scan {k + 1}"))]
            if cad_path is not None:
                shutil.copyfile(cad_path, d / cad_path.name)
                paths.append(str(d / cad_path.name))
            jobs.append((job_id, paths, params))
    except (HTTPException, QueueFull, OSError) as exc:
        for j in staged:
            c.store.delete(j, "inspection")
        c.store.delete(batch_id, "batch")
        if isinstance(exc, QueueFull):
            raise HTTPException(429, str(exc)) from None
        raise
    c.store.set_params(batch_id, {"jobs": [j[0] for j in jobs]}, status="done")
    for job_id, paths, params in jobs:
        c.store.submit(job_id, run_inspection, paths, params)
    return {"id": batch_id, "jobs": [j[0] for j in jobs]}


@router.get("/api/batches/{batch_id}", response_model=Batch, operation_id="get_batch")
def get_batch(batch_id: str, c: Context = Depends(ctx)) -> dict:
    b = c.store.get(batch_id, "batch", with_params=True)
    if b is None:
        raise HTTPException(404, f"no batch {batch_id}")
    jobs = [j for j in (c.store.get(i, "inspection") for i in b["params"]["jobs"]) if j is not None]
    for j in jobs:
        j.pop("result", None)
    states = {j["status"] for j in jobs}
    status = "running" if states & {"queued", "running"} else ("failed" if "failed" in states else "done")
    return {
        "id": batch_id,
        "status": status,
        "jobs": jobs,
        "progress": sum(j["progress"] for j in jobs) / max(1, len(jobs)),
        "verdicts": {v: sum(j["verdict"] == v for j in jobs) for v in ("pass", "fail")},
    }


async def _batch_base(options: InspectForm, cad, c: Context) -> tuple[dict, bool]:
    """The parameters every job of a batch shares, and whether a plan gives them."""
    if options.plan is None:
        if cad is None:
            raise HTTPException(422, "cad: an upload is required (or a plan)")
        req = request_model(InspectRequest, InspectOptions(**options.model_dump(exclude={"plan"})))
        return {"request": req.model_dump(), "cad_name": upload_name(cad, "cad")}, False
    if cad is not None:
        raise HTTPException(422, "plan: the plan has the CAD; upload only the scans")
    return plan_params(options, c), True
