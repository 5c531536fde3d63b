"""FastAPI application: inspections, alignments, stitches and batches as jobs in worker processes,
state in SQLite + a data folder, bounded queue (429), upload limit (413), token when exposed beyond
loopback. The routes live in one module per job kind; this module only assembles them."""

from __future__ import annotations

import builtins
import hmac
import json
import os
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

LOOPBACK = {"127.0.0.1", "localhost", "::1"}


def default_data_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "scanqc"


def build(
    *,
    max_upload_mb: float = 512.0,
    data_dir: str | None = None,
    host: str = "127.0.0.1",
    token: str | None = None,
    workers: int | None = None,
    max_pending: int | None = None,
    engine: str = "local",
    ray_address: str | None = None,
    ray_ship: bool = False,
    ui_inbox=None,
) -> FastAPI:
    from scanqc.app.api import alignments, comparisons, inspections, odometry, plans, rgbd, stitches, ui_uploads
    from scanqc.app.api.context import Context
    from scanqc.app.api.jobs import JobStore
    from scanqc.app.api.models import Health
    from scanqc.registration import __version__
    from scanqc.registration.io import available_formats

    token = token or os.environ.get("SCANQC_API_TOKEN")
    if host not in LOOPBACK and not token:
        raise ValueError("an API token is required when binding beyond loopback (--token or SCANQC_API_TOKEN)")
    store = JobStore(
        Path(data_dir) if data_dir else default_data_dir(),
        workers=workers,
        max_pending=max_pending,
        engine=engine,
        ray_address=ray_address,
        ray_ship=ray_ship,
    )
    formats = available_formats()

    @asynccontextmanager
    async def lifespan(_app):
        yield
        store.close()

    api = FastAPI(title="ScanQC API", version=__version__, docs_url="/docs", lifespan=lifespan)
    api.state.store = store
    api.state.ctx = Context(
        store=store,
        limit=int(max_upload_mb * 1024 * 1024),
        max_upload_mb=max_upload_mb,
        point_exts=frozenset(formats["points"]) | frozenset(formats["mesh"]),
        mesh_exts=frozenset(formats["mesh"]),
    )
    _guard(api, token, api.state.ctx, open_prefix=None if ui_inbox is None else ui_uploads.PREFIX)
    api.add_middleware(
        BodyLimit,
        limit=api.state.ctx.limit + 64 * 1024,
        max_upload_mb=max_upload_mb,
        open_prefix=None if ui_inbox is None else ui_uploads.PREFIX,
    )

    @api.exception_handler(RequestValidationError)
    async def invalid(_request: Request, exc: RequestValidationError):
        from scanqc.app.requests import problem

        return JSONResponse({"detail": problem(exc.errors())}, status_code=422)

    @api.get("/api/health", response_model=Health, operation_id="health")
    def health() -> dict:
        pool = store.pool_state()
        return {"status": "ok" if pool["state"] == "ok" else "degraded", "version": __version__, "pool": pool}

    for module in (inspections, alignments, stitches, rgbd, comparisons, odometry, plans):
        api.include_router(module.router)
    if ui_inbox is not None:  # scanqc serve: the UI page's chunked uploads (their key is the credential)
        api.include_router(ui_uploads.router_for(ui_inbox))
    _flat_form_schemas(api)
    return api


def _flat_form_schemas(api: FastAPI) -> None:
    """A multipart body made of a form model and files comes out of FastAPI as ``allOf: [model]`` plus
    the file properties; generated clients (openapi-python-client) keep only the model and lose the
    files. Merge the model's fields into the body schema itself: one flat object, the same meaning."""
    plain = api.openapi

    def openapi() -> dict:
        if api.openapi_schema is None:
            schema = plain()
            comps = schema.get("components", {}).get("schemas", {})
            for body in comps.values():
                refs = body.get("allOf") or []
                if body.get("properties") is None or not all("$ref" in r for r in refs) or not refs:
                    continue
                props, required = {}, []
                for r in refs:
                    base = comps[r["$ref"].rsplit("/", 1)[-1]]
                    props.update(base.get("properties", {}))
                    required += base.get("required", [])
                body["properties"] = {**props, **body["properties"]}
                body["required"] = sorted(set(required) | set(body.get("required", [])))
                del body["allOf"]
            api.openapi_schema = schema
        return api.openapi_schema

    api.openapi = openapi


def _guard(api: FastAPI, token: str | None, c, open_prefix: str | None = None) -> None:
    """Token on every request but health and the UI page's uploads (when one is set); a declared body
    past the limit is 413 (for the page's uploads a chunk's own limit: the whole file's is the inbox's)."""
    from scanqc.app.api.ui_uploads import MAX_CHUNK

    @api.middleware("http")
    async def guard(request: Request, call_next):
        path = request.url.path
        if token and path != "/api/health" and not (open_prefix and path.startswith(open_prefix)):
            given = request.headers.get("authorization", "").removeprefix("Bearer ").strip()
            if not hmac.compare_digest(
                given.encode("utf-8", "surrogateescape"), token.encode("utf-8", "surrogateescape")
            ):
                return JSONResponse(
                    {"detail": "missing or wrong API token (Authorization: Bearer ...)"}, status_code=401
                )
        size, chunk = request.headers.get("content-length"), open_prefix and path.startswith(open_prefix)
        if size is not None and size.isdigit() and int(size) > (MAX_CHUNK if chunk else c.limit) + 64 * 1024:
            return JSONResponse({"detail": f"upload larger than the {c.max_upload_mb:g} MB limit"}, status_code=413)
        return await call_next(request)


class BodyLimit:
    """Refuse a request body past the limit as its bytes arrive (413), whatever its headers say: a
    chunked upload has no Content-Length, and without this it would be on disk before the check."""

    def __init__(self, app, *, limit: int, max_upload_mb: float, open_prefix: str | None = None) -> None:
        self.app, self.limit, self.mb, self.open_prefix = app, limit, max_upload_mb, open_prefix

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or (self.open_prefix and scope["path"].startswith(self.open_prefix)):
            return await self.app(scope, receive, send)  # the page's chunks: their route reads at most MAX_CHUNK
        seen, started = 0, False

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _TooLarge()
            return message

        async def watched(message):
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, watched)
        except BaseException as exc:  # _TooLarge, possibly inside an exception group from a task group
            if not _too_large(exc) or started:
                raise
            body = json.dumps({"detail": f"upload larger than the {self.mb:g} MB limit"}).encode()
            await send(
                {
                    "type": "http.response.start",
                    "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
                }
            )
            await send({"type": "http.response.body", "body": body})


class _TooLarge(BaseException):
    """Raised from inside the body stream: a BaseException, so no parser's ``except Exception`` turns
    it into a 400."""


def _too_large(exc: BaseException) -> bool:
    if isinstance(exc, _TooLarge):
        return True
    group = getattr(builtins, "BaseExceptionGroup", None)  # Python 3.11 on (anyio's backport is one on 3.10)
    return group is not None and isinstance(exc, group) and any(_too_large(e) for e in exc.exceptions)


def create_app(**settings):
    """The FastAPI application with these settings (:func:`build`)."""
    return build(**settings)
