"""The routes every job kind has: get one, list, delete, and its output files (each declared with
its own binary media type in the OpenAPI schema)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import FileResponse

from scanqc.app.api.context import Context, ctx, job_or_404
from scanqc.app.api.models import Deleted, JobList


def add_job_routes(router: APIRouter, kind: str, plural: str, model, files: dict[str, str]) -> None:
    """GET /api/{plural}/{id} (``model``), GET /api/{plural}, DELETE /api/{plural}/{id}, and
    GET /api/{plural}/{id}/{file} for each of ``files`` (name -> media type)."""

    def get_job(job_id: str, c: Context = Depends(ctx)):
        return job_or_404(c, job_id, kind)

    def list_jobs(
        limit: int = Query(20, ge=1, le=200), offset: int = Query(0, ge=0, le=10**9), c: Context = Depends(ctx)
    ):
        items, total = c.store.list(kind, limit=limit, offset=offset)
        return {"items": items, "total": total, "limit": limit, "offset": offset}

    def delete_job(job_id: str, c: Context = Depends(ctx)):
        job = job_or_404(c, job_id, kind)
        if job["status"] in ("queued", "running"):
            raise HTTPException(409, "the job is still running")
        c.store.delete(job_id, kind)
        return {"id": job_id, "deleted": True}

    name = kind.capitalize()
    router.add_api_route(
        f"/api/{plural}",
        list_jobs,
        methods=["GET"],
        response_model=JobList,
        summary=f"Past {plural}, newest first",
        operation_id=f"list_{plural}",
    )
    router.add_api_route(
        f"/api/{plural}/{{job_id}}",
        get_job,
        methods=["GET"],
        response_model=model,
        summary=f"{name} job: status, progress, result",
        operation_id=f"get_{kind}",
    )
    router.add_api_route(
        f"/api/{plural}/{{job_id}}",
        delete_job,
        methods=["DELETE"],
        response_model=Deleted,
        summary=f"Remove a finished {kind} and its files",
        operation_id=f"delete_{kind}",
    )
    for filename, media in files.items():
        router.add_api_route(
            f"/api/{plural}/{{job_id}}/{filename}",
            _file_route(kind, filename, media),
            methods=["GET"],
            response_class=FileResponse,
            summary=f"{filename} of a finished {kind}",
            operation_id=f"get_{kind}_{filename.replace('.', '_')}",
            responses={
                200: {"content": {media: {"schema": {"type": "string", "format": "binary"}}}, "description": filename},
                409: {"description": "the job has not produced this file"},
            },
        )


def _file_route(kind: str, filename: str, media: str):
    def get_file(job_id: str, c: Context = Depends(ctx)):
        job = job_or_404(c, job_id, kind)
        path = c.store.job_dir(job_id) / "out" / filename
        if job["status"] != "done" or not path.is_file():
            raise HTTPException(409, f"job is {job['status']}: no {filename}")
        return FileResponse(path, media_type=media, filename=filename)

    return get_file
