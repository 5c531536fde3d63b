"""FastAPI application: inspections and alignments as jobs in worker processes, state in SQLite +
a data folder, bounded queue (429), upload limit (413), token when exposed beyond loopback."""

from __future__ import annotations

import hmac
import os
from pathlib import Path

from fastapi import FastAPI, File, Form, HTTPException, Query, Request, UploadFile
from fastapi.responses import FileResponse, JSONResponse

LOOPBACK = {"127.0.0.1", "localhost", "::1"}
FILES = {"report.pdf": "application/pdf", "report.html": "text/html", "deviations.csv": "text/csv",
         "deviation.ply": "application/octet-stream"}


def default_data_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "scanqc"


def build(*, max_upload_mb: float = 512.0, data_dir: str | None = None, host: str = "127.0.0.1", token: str | None = None,
          workers: int | None = None, max_pending: int | None = None) -> FastAPI:
    from registration import __version__
    from registration.io import available_formats

    from .jobs import JobStore, QueueFull, run_alignment, run_inspection

    token = token or os.environ.get("SCANQC_API_TOKEN")
    if host not in LOOPBACK and not token:
        raise ValueError("an API token is required when binding beyond loopback (--token or SCANQC_API_TOKEN)")
    store = JobStore(Path(data_dir) if data_dir else default_data_dir(), workers=workers, max_pending=max_pending)
    limit = int(max_upload_mb * 1024 * 1024)
    formats = available_formats()
    point_exts = set(formats["points"]) | set(formats["mesh"])
    mesh_exts = set(formats["mesh"])
    from contextlib import asynccontextmanager

    @asynccontextmanager
    async def lifespan(_app):
        yield
        store.close()

    api = FastAPI(title="ScanQC API", version=__version__, docs_url="/docs", lifespan=lifespan)
    api.state.store = store

    @api.middleware("http")
    async def guard(request: Request, call_next):
        if token and request.url.path != "/api/health":
            given = request.headers.get("authorization", "").removeprefix("Bearer ").strip()
            if not hmac.compare_digest(given, token):
                return JSONResponse({"detail": "missing or wrong API token (Authorization: Bearer ...)"}, status_code=401)
        size = request.headers.get("content-length")
        if size is not None and size.isdigit() and int(size) > limit + 64 * 1024:
            return JSONResponse({"detail": f"upload larger than the {max_upload_mb:g} MB limit"}, status_code=413)
        return await call_next(request)

    @api.get("/api/health")
    def health() -> dict:
        return {"status": "ok", "version": __version__}

    async def save(upload: UploadFile, dest_dir: Path, stem: str, allowed: set[str], what: str) -> Path:
        name = Path(upload.filename or "").name
        ext = Path(name).suffix.lower()
        if ext not in allowed:
            raise HTTPException(415, f"{what}: unknown format '{ext or name}'; use one of {', '.join(sorted(allowed))}")
        dest = dest_dir / f"{stem}{ext}"  # uploaded names never choose a path on disk
        total = 0
        with open(dest, "wb") as fh:
            while chunk := await upload.read(1 << 20):
                total += len(chunk)
                if total > limit:
                    raise HTTPException(413, f"{what} larger than the {max_upload_mb:g} MB limit")
                fh.write(chunk)
        if total == 0:
            raise HTTPException(422, f"{what} is empty")
        return dest

    async def launch(kind: str, params: dict, uploads: list, fn) -> dict:
        """Create the job (429 when the queue is full), store its uploads, hand it to a worker."""
        try:
            job_id = store.create(kind, params)
        except QueueFull as exc:
            raise HTTPException(429, str(exc)) from None
        d = store.job_dir(job_id)
        try:
            paths = [str(await save(up, d, stem, allowed, stem)) for up, stem, allowed in uploads]
        except HTTPException:
            store.delete(job_id, kind)
            raise
        store.submit(job_id, fn, *paths, params)
        return {"id": job_id}

    def _job_or_404(job_id: str, kind: str) -> dict:
        job = store.get(job_id, kind)
        if job is None:
            raise HTTPException(404, f"no {kind} job {job_id}")
        return job

    @api.post("/api/inspections", status_code=202)
    async def create_inspection(
        scan: UploadFile = File(...), cad: UploadFile = File(...), tolerance: float | None = Form(None),
        upper: float | None = Form(None), lower: float | None = Form(None), pass_pct: float = Form(99.5),
    ) -> dict:
        import math

        if tolerance is None and upper is None:
            raise HTTPException(422, "give tolerance, or upper (and optionally lower)")
        for nm, v in (("tolerance", tolerance), ("upper", upper), ("lower", lower), ("pass_pct", pass_pct)):
            if v is not None and not math.isfinite(v):
                raise HTTPException(422, f"{nm} must be a finite number")
        if tolerance is not None and tolerance <= 0:
            raise HTTPException(422, "tolerance must be positive")
        if upper is not None and lower is not None and not lower < upper:
            raise HTTPException(422, "lower must be below upper")
        if not 0 < pass_pct <= 100:
            raise HTTPException(422, "pass_pct must be in (0, 100]")
        params = {"tolerance": tolerance, "upper": upper, "lower": lower, "pass_pct": pass_pct,
                  "scan_name": Path(scan.filename or "scan").name[:200], "cad_name": Path(cad.filename or "cad").name[:200]}
        return await launch("inspection", params, [(scan, "scan", point_exts), (cad, "cad", mesh_exts)], run_inspection)

    def listing(kind: str, limit: int, offset: int) -> dict:
        items, total = store.list(kind, limit=limit, offset=offset)
        return {"items": items, "total": total, "limit": limit, "offset": offset}

    def removal(kind: str, job_id: str) -> dict:
        job = _job_or_404(job_id, kind)
        if job["status"] in ("queued", "running"):
            raise HTTPException(409, "the job is still running")
        store.delete(job_id, kind)
        return {"id": job_id, "deleted": True}

    @api.get("/api/inspections")
    def list_inspections(limit: int = Query(20, ge=1, le=200), offset: int = Query(0, ge=0, le=10**9)) -> dict:
        """Past inspections, newest first, with their verdicts."""
        return listing("inspection", limit, offset)

    @api.get("/api/alignments")
    def list_alignments(limit: int = Query(20, ge=1, le=200), offset: int = Query(0, ge=0, le=10**9)) -> dict:
        return listing("alignment", limit, offset)

    @api.delete("/api/alignments/{job_id}")
    def delete_alignment(job_id: str) -> dict:
        return removal("alignment", job_id)

    @api.get("/api/inspections/{job_id}")
    def get_inspection(job_id: str) -> dict:
        return _job_or_404(job_id, "inspection")

    @api.get("/api/inspections/{job_id}/{filename}")
    def inspection_file(job_id: str, filename: str):
        job = _job_or_404(job_id, "inspection")
        if filename not in FILES:
            raise HTTPException(404, f"no file {filename!r}; one of {', '.join(FILES)}")
        path = store.job_dir(job_id) / "out" / filename
        if job["status"] != "done" or not path.is_file():
            raise HTTPException(409, f"job is {job['status']}: no {filename}")
        return FileResponse(path, media_type=FILES[filename], filename=filename)

    @api.delete("/api/inspections/{job_id}")
    def delete_inspection(job_id: str) -> dict:
        """Remove a finished inspection and its files."""
        return removal("inspection", job_id)

    @api.post("/api/batches", status_code=202)
    async def create_batch(
        cad: UploadFile = File(...), scans: list[UploadFile] = File(...), tolerance: float = Form(...),
        pass_pct: float = Form(99.5),
    ) -> dict:
        """Many scans against one CAD: one inspection job per scan (the same jobs as /api/inspections)."""
        import math
        import shutil as _sh

        if not (math.isfinite(tolerance) and tolerance > 0):
            raise HTTPException(422, "tolerance must be a positive number")
        if not (math.isfinite(pass_pct) and 0 < pass_pct <= 100):
            raise HTTPException(422, "pass_pct must be in (0, 100]")
        if not scans:
            raise HTTPException(422, "give at least one scan")
        if store.pending() + len(scans) > store.max_pending:
            raise HTTPException(429, f"{len(scans)} jobs would exceed the queue of {store.max_pending}; try again later")
        batch_id = store.create("batch", {"jobs": []})
        bdir = store.job_dir(batch_id)
        try:
            cad_path = await save(cad, bdir, "cad", mesh_exts, "cad")
            jobs = []
            for k, up in enumerate(scans):
                params = {"tolerance": tolerance, "upper": None, "lower": None, "pass_pct": pass_pct, "batch": batch_id,
                          "scan_name": Path(up.filename or f"scan{k}").name[:200], "cad_name": Path(cad.filename or "cad").name[:200]}
                job_id = store.create("inspection", params)
                d = store.job_dir(job_id)
                s_path = await save(up, d, "scan", point_exts, f"scan {k + 1}")
                c_path = d / cad_path.name
                _sh.copyfile(cad_path, c_path)
                jobs.append((job_id, s_path, c_path, params))
        except (HTTPException, QueueFull) as exc:
            for j in locals().get("jobs", []):
                store.delete(j[0], "inspection")
            store.delete(batch_id, "batch")
            if isinstance(exc, QueueFull):
                raise HTTPException(429, str(exc)) from None
            raise
        store.set_params(batch_id, {"jobs": [j[0] for j in jobs]}, status="done")
        for job_id, s_path, c_path, params in jobs:
            store.submit(job_id, run_inspection, str(s_path), str(c_path), params)
        return {"id": batch_id, "jobs": [j[0] for j in jobs]}

    @api.get("/api/batches/{batch_id}")
    def get_batch(batch_id: str) -> dict:
        b = store.get(batch_id, "batch", with_params=True)
        if b is None:
            raise HTTPException(404, f"no batch {batch_id}")
        jobs = [store.get(j, "inspection") for j in b["params"]["jobs"]]
        jobs = [j for j in jobs if j is not None]
        for j in jobs:
            j.pop("result", None)
        states = {j["status"] for j in jobs}
        status = "running" if states & {"queued", "running"} else ("failed" if "failed" in states else "done")
        return {"id": batch_id, "status": status, "jobs": jobs,
                "progress": sum(j["progress"] for j in jobs) / max(1, len(jobs)),
                "verdicts": {v: sum(j["verdict"] == v for j in jobs) for v in ("pass", "fail")}}

    @api.post("/api/alignments", status_code=202)
    async def create_alignment(
        source: UploadFile = File(...), target: UploadFile = File(...), voxel: float | None = Form(None),
        method: str = Form("point_to_plane"),
    ) -> dict:
        import math

        from registration.config import METHODS

        if method not in METHODS:
            raise HTTPException(422, f"method must be one of {', '.join(METHODS)}")
        if voxel is not None and not (math.isfinite(voxel) and voxel > 0):
            raise HTTPException(422, "voxel must be a positive number")
        params = {"voxel": voxel, "method": method}
        return await launch("alignment", params, [(source, "source", point_exts), (target, "target", point_exts)], run_alignment)

    @api.get("/api/alignments/{job_id}")
    def get_alignment(job_id: str) -> dict:
        return _job_or_404(job_id, "alignment")

    return api
