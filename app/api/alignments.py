"""POST /api/alignments and the alignment job routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, UploadFile

from scanqc.app.api.context import Context, ctx, init_matrix, known_fields, launch, request_model, upload_name
from scanqc.app.api.jobroutes import add_job_routes
from scanqc.app.api.models import AlignmentJob, Created
from scanqc.app.requests import AlignOptions, AlignRequest

FILES = {"aligned.ply": "application/octet-stream"}

router = APIRouter(tags=["alignments"])


@router.post(
    "/api/alignments",
    status_code=202,
    response_model=Created,
    operation_id="create_alignment",
    dependencies=[Depends(known_fields(AlignOptions, "source", "target", "init"))],
)
async def create_alignment(
    options: Annotated[AlignOptions, Form()],
    source: UploadFile = File(...),
    target: UploadFile = File(...),
    init: UploadFile | None = File(
        None, description="Known 4x4 T_target_source (text or JSON): skips the global stage."
    ),
    c: Context = Depends(ctx),
) -> dict:
    """Register source onto target (the options of `scanqc align`); with save_aligned the moved
    source is served as aligned.ply when the registration is trusted."""
    from scanqc.app.api.workers import run_alignment

    req = request_model(AlignRequest, options, init=await init_matrix(init))
    return await launch(
        c,
        "alignment",
        {
            "request": req.model_dump(),
            "source_name": upload_name(source, "source"),
            "target_name": upload_name(target, "target"),
        },
        [(source, "source", c.point_exts, "source"), (target, "target", c.point_exts, "target")],
        run_alignment,
    )


add_job_routes(router, "alignment", "alignments", AlignmentJob, FILES)
