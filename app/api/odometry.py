"""POST /api/odometry and the odometry job routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, UploadFile

from scanqc.app.api.context import Context, ctx, known_fields, launch, request_model, upload_name
from scanqc.app.api.jobroutes import add_job_routes
from scanqc.app.api.models import Created, OdometryJob
from scanqc.app.requests import OdometryRequest

FILES = {
    "poses.txt": "text/plain",
    "trajectory.tum": "text/plain",
    "map.laz": "application/octet-stream",
    "summary.json": "application/json",
}

router = APIRouter(tags=["odometry"])


@router.post(
    "/api/odometry",
    status_code=202,
    response_model=Created,
    operation_id="create_odometry",
    dependencies=[Depends(known_fields(OdometryRequest, "frames"))],
)
async def create_odometry(
    options: Annotated[OdometryRequest, Form()],
    frames: UploadFile = File(..., description="a zip of the sequence's frames (KITTI .bin, PCD, PLY, LAS/LAZ)"),
    c: Context = Depends(ctx),
) -> dict:
    """A LiDAR sequence (a zip of its frames) to a trajectory and a map (the options of `scanqc odometry`)."""
    from scanqc.app.api.workers import run_odometry

    req = request_model(OdometryRequest, options)
    return await launch(
        c,
        "odometry",
        {"request": req.model_dump(), "max_bytes": 4 * c.limit, "frames_name": upload_name(frames, "frames.zip")},
        [(frames, "frames", frozenset({".zip"}), "frames")],
        run_odometry,
    )


add_job_routes(router, "odometry", "odometry", OdometryJob, FILES)
