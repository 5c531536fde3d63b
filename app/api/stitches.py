"""POST /api/stitches and the stitch job routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, HTTPException, UploadFile

from scanqc.app.api.context import Context, ctx, known_fields, launch, request_model, upload_name
from scanqc.app.api.jobroutes import add_job_routes
from scanqc.app.api.models import Created, StitchJob
from scanqc.app.requests import StitchRequest

FILES = {
    "poses.json": "application/json",
    "merged.ply": "application/octet-stream",
    "fused.ply": "application/octet-stream",
    "summary.json": "application/json",
}

router = APIRouter(tags=["stitches"])


@router.post(
    "/api/stitches",
    status_code=202,
    response_model=Created,
    operation_id="create_stitch",
    dependencies=[Depends(known_fields(StitchRequest, "scans"))],
)
async def create_stitch(
    options: Annotated[StitchRequest, Form()],
    scans: list[UploadFile] = File(...),
    c: Context = Depends(ctx),
) -> dict:
    """Stitch two or more scans into one model (the options of `scanqc stitch`)."""
    from scanqc.app.api.workers import run_stitch

    req = request_model(StitchRequest, options)
    from pathlib import Path

    from scanqc.registration.io import MULTI_SCAN_FORMATS

    if len(scans) < 2 and not (scans and Path(scans[0].filename or "").suffix.lower() in MULTI_SCAN_FORMATS):
        raise HTTPException(422, "give at least two scans to stitch (or one E57 / PTX file of several scans)")
    names = [upload_name(s, f"scan{k}") for k, s in enumerate(scans)]
    uploads = [(s, f"scan{k:03d}", c.point_exts, f"scan {k + 1}") for k, s in enumerate(scans)]
    return await launch(c, "stitch", {"request": req.model_dump(), "names": names}, uploads, run_stitch)


add_job_routes(router, "stitch", "stitches", StitchJob, FILES)
