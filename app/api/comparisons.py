"""POST /api/comparisons and the comparison job routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, UploadFile

from scanqc.app.api.context import Context, ctx, known_fields, launch, request_model, upload_name
from scanqc.app.api.jobroutes import add_job_routes
from scanqc.app.api.models import ComparisonJob, Created
from scanqc.app.requests import CompareRequest

FILES = {
    "compare.ply": "application/octet-stream",
    "compare.csv": "text/csv",
    "report.html": "text/html",
    "report.pdf": "application/pdf",
    "summary.json": "application/json",
}

router = APIRouter(tags=["comparisons"])


@router.post(
    "/api/comparisons",
    status_code=202,
    response_model=Created,
    operation_id="create_comparison",
    dependencies=[Depends(known_fields(CompareRequest, "reference", "compared", "core_points"))],
)
async def create_comparison(
    options: Annotated[CompareRequest, Form()],
    reference: UploadFile = File(..., description="the reference epoch: a scan, or a mesh (C2M's must be one)"),
    compared: UploadFile = File(..., description="the compared epoch: a scan"),
    core_points: UploadFile | None = File(None, description="M3C2 core points (instead of core_spacing)"),
    c: Context = Depends(ctx),
) -> dict:
    """Compare two epochs of a surface without a CAD: C2C, C2M or M3C2 with a level of detection (the options
    of `scanqc compare`)."""
    from scanqc.app.api.workers import run_comparison

    req = request_model(CompareRequest, options)
    ref_exts = c.mesh_exts if req.method == "c2m" else c.point_exts | c.mesh_exts
    uploads = [(reference, "reference", ref_exts, "reference"), (compared, "compared", c.point_exts, "compared")]
    if core_points is not None:
        uploads.append((core_points, "core", c.point_exts, "core_points"))
    params = {
        "request": req.model_dump(),
        "reference_name": upload_name(reference, "reference"),
        "compared_name": upload_name(compared, "compared"),
    }
    return await launch(c, "comparison", params, uploads, run_comparison)


add_job_routes(router, "comparison", "comparisons", ComparisonJob, FILES)
