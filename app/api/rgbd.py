"""POST /api/rgbd and the RGB-D job routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, UploadFile

from scanqc.app.api.context import Context, ctx, known_fields, launch, request_model, upload_name
from scanqc.app.api.jobroutes import add_job_routes
from scanqc.app.api.models import Created, RgbdJob
from scanqc.app.requests import RgbdRequest

FILES = {"trajectory.log": "text/plain", "fused.ply": "application/octet-stream", "summary.json": "application/json"}

router = APIRouter(tags=["rgbd"])


@router.post(
    "/api/rgbd",
    status_code=202,
    response_model=Created,
    operation_id="create_rgbd",
    dependencies=[Depends(known_fields(RgbdRequest, "sequence"))],
)
async def create_rgbd(
    options: Annotated[RgbdRequest, Form()],
    sequence: UploadFile = File(..., description="a zip of the sequence's folder"),
    c: Context = Depends(ctx),
) -> dict:
    """An RGB-D sequence (a zip of a Redwood- or TUM-layout folder) to camera poses and a coloured mesh
    (the options of `scanqc rgbd`)."""
    from scanqc.app.api.workers import run_rgbd

    req = request_model(RgbdRequest, options)
    return await launch(
        c,
        "rgbd",
        {"request": req.model_dump(), "max_bytes": 4 * c.limit, "sequence_name": upload_name(sequence, "sequence.zip")},
        [(sequence, "sequence", frozenset({".zip"}), "sequence")],
        run_rgbd,
    )


add_job_routes(router, "rgbd", "rgbd", RgbdJob, FILES)
