"""What every route shares: the settings and the job store (on ``app.state``), uploads saved under
names the client never chooses, request models from form fields, and job launching."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fastapi import HTTPException, Request, UploadFile

from scanqc.app.requests import RequestError, build, parse_matrix


@dataclass(frozen=True)
class Context:
    store: object  # jobs.JobStore
    limit: int  # bytes per upload
    max_upload_mb: float
    point_exts: frozenset
    mesh_exts: frozenset


def ctx(request: Request) -> Context:
    return request.app.state.ctx


def known_fields(form: type | None, *files: str):
    """A route dependency: 422 naming every form field the endpoint does not take. FastAPI would drop it
    silently, and a client's typo (or the command line's ``--no-csv`` sent as ``no_csv``) would run with the
    default instead of what was asked."""
    known = set(files) | (set(form.model_fields) if form is not None else set())

    async def check(request: Request) -> None:
        if not request.headers.get("content-type", "").startswith(("multipart/form-data", "application/x-www-form")):
            return
        unknown = sorted(set((await request.form()).keys()) - known)
        if unknown:
            raise HTTPException(422, "; ".join(_unknown(name, known) for name in unknown))

    return check


def _unknown(name: str, known: set) -> str:
    flag = name.removeprefix("no_")
    if flag != name and flag in known:
        return f"{name}: not a field; --no-{flag.replace('_', '-')} on the command line is {flag}=false here"
    return f"{name}: not a field of this endpoint (it takes {', '.join(sorted(known))})"


async def save_upload(c: Context, upload: UploadFile, dest_dir: Path, stem: str, allowed, what: str) -> Path:
    """Store an upload as ``stem.<ext>`` (its name never chooses a path); 415 for an unknown format,
    413 past the limit (counted while reading, whatever the headers say), 422 when empty."""
    name = Path(upload.filename or "").name
    ext = Path(name).suffix.lower()
    if ext not in allowed:
        raise HTTPException(415, f"{what}: unknown format '{ext or name}'; use one of {', '.join(sorted(allowed))}")
    dest = dest_dir / f"{stem}{ext}"
    total = 0
    with open(dest, "wb") as fh:
        while chunk := await upload.read(1 << 20):
            total += len(chunk)
            if total > c.limit:
                raise HTTPException(413, f"{what} larger than the {c.max_upload_mb:g} MB limit")
            fh.write(chunk)
    if total == 0:
        raise HTTPException(422, f"{what} is empty")
    return dest


async def init_matrix(upload: UploadFile | None):
    """The optional ``init`` upload (text or JSON 4x4) as a nested list; 422 when unreadable."""
    if upload is None:
        return None
    data = await upload.read(64 * 1024)
    try:
        return parse_matrix(data.decode("utf-8", errors="replace"), name="init")
    except RequestError as exc:
        raise HTTPException(422, str(exc)) from None


def request_model(model, options, **extra):
    """The whole request model from the form's options model and the uploaded extras; 422 with the
    same text as the CLI."""
    try:
        return build(model, **options.model_dump(), **extra)
    except RequestError as exc:
        raise HTTPException(422, str(exc)) from None


def upload_name(upload: UploadFile, default: str) -> str:
    return Path(upload.filename or default).name[:200]


async def launch(c: Context, kind: str, params: dict, uploads: list, fn) -> dict:
    """Create the job (429 when the queue is full), store its uploads, hand it to a worker. Nothing
    is left queued when an upload is refused."""
    from scanqc.app.api.jobs import QueueFull

    try:
        job_id = c.store.create(kind, params)
    except QueueFull as exc:
        raise HTTPException(429, str(exc)) from None
    d = c.store.job_dir(job_id)
    try:
        paths = [str(await save_upload(c, up, d, stem, allowed, what)) for up, stem, allowed, what in uploads]
    except BaseException:
        c.store.delete(job_id, kind)
        raise
    c.store.submit(job_id, fn, paths, params)
    return {"id": job_id}


def job_or_404(c: Context, job_id: str, kind: str) -> dict:
    job = c.store.get(job_id, kind)
    if job is None:
        raise HTTPException(404, f"no {kind} job {job_id}")
    return job
