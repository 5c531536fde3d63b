"""``POST /api/ui-uploads/{key}``: the UI page's chunked uploads (see :mod:`scanqc.app.uploads`).

Mounted only by ``scanqc serve``, where the UI and the API share a process. The key is the
credential (a secret each browser tab's page is given over its own websocket), so these requests
need no API token; the page's origin is the UI's port on the host the request came to, and only
it gets the CORS headers that let the page read the answer. A chunk is at most 16 MB and is read
as it arrives: a body past that is refused before it is held."""

from __future__ import annotations

from urllib.parse import urlsplit

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from scanqc.app.uploads import UploadInbox, UploadRefused

PREFIX = "/api/ui-uploads/"
MAX_CHUNK = 16 * 2**20


def _cors(request: Request, inbox: UploadInbox) -> dict[str, str]:
    origin = request.headers.get("origin")
    if not origin:
        return {}
    o, host = urlsplit(origin), urlsplit(f"//{request.headers.get('host', '')}")
    if o.hostname != host.hostname or (inbox.ui_port is not None and o.port != inbox.ui_port):
        return {}
    return {
        "Access-Control-Allow-Origin": origin,
        "Vary": "Origin",
        "Access-Control-Allow-Methods": "POST, OPTIONS",
        "Access-Control-Allow-Headers": "Content-Type",
        "Access-Control-Max-Age": "600",
    }


async def _body(request: Request) -> bytes:
    parts, n = [], 0
    async for piece in request.stream():
        n += len(piece)
        if n > MAX_CHUNK:
            raise UploadRefused(413, f"a chunk is at most {MAX_CHUNK // 2**20} MB")
        parts.append(piece)
    return b"".join(parts)


def router_for(inbox: UploadInbox) -> APIRouter:
    router = APIRouter(tags=["ui"], include_in_schema=False)

    @router.options(PREFIX + "{key}")
    async def preflight(key: str, request: Request) -> Response:
        return Response(status_code=204, headers=_cors(request, inbox))

    @router.post(PREFIX + "{key}")
    async def chunk(
        key: str,
        request: Request,
        name: str = Query(..., max_length=255),
        size: int = Query(..., ge=0),
        offset: int = Query(..., ge=0),
    ) -> JSONResponse:
        headers = _cors(request, inbox)
        try:
            data = await _body(request)
            out = await run_in_threadpool(inbox.receive, key, name, size, offset, data)
        except UploadRefused as exc:
            return JSONResponse({"detail": str(exc)}, status_code=exc.status, headers=headers)
        return JSONResponse(out, headers=headers)

    return router
