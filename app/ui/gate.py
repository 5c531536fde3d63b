"""The UI's door (and its page, :mod:`.page`). Served beyond loopback: every HTTP request and websocket handshake of the
viser server must carry the token. The browser passes it once (``/?token=...``), gets it back as an
HttpOnly cookie (a keyed digest, not the token itself) and is redirected to the plain URL; requests
without it get 401.

viser 1.1 serves its page and its websocket through ``websockets.asyncio.server.serve`` with a
``process_request`` hook; :func:`install` wraps that hook for the one port the UI listens on."""

from __future__ import annotations

import hashlib
import hmac
import http
from urllib.parse import parse_qs, urlsplit

COOKIE = "scanqc_ui"


def cookie_value(token: str) -> str:
    return hmac.new(token.encode("utf-8"), b"scanqc-ui-session", hashlib.sha256).hexdigest()


def _cookies(header: str | None) -> dict[str, str]:
    out = {}
    for part in (header or "").split(";"):
        k, _, v = part.strip().partition("=")
        if k:
            out[k] = v
    return out


def check(request, token: str):
    """None to let the request through, else the response that refuses (401) or sets the cookie (303)."""
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    want = cookie_value(token)
    if hmac.compare_digest(_cookies(request.headers.get("Cookie")).get(COOKIE, "").encode(), want.encode()):
        return None
    url = urlsplit(request.path)
    given = (parse_qs(url.query).get("token") or [""])[0]
    if given and hmac.compare_digest(
        given.encode("utf-8", "surrogateescape"), token.encode("utf-8", "surrogateescape")
    ):
        headers = Headers(
            {
                "Location": url.path or "/",
                "Set-Cookie": f"{COOKIE}={want}; HttpOnly; SameSite=Strict; Path=/",
                "Content-Length": "0",
            }
        )
        return Response(http.HTTPStatus.SEE_OTHER, "See Other", headers, b"")
    body = b"ScanQC: this UI needs its token: open /?token=... once (the token given to scanqc serve).\n"
    return Response(
        http.HTTPStatus.UNAUTHORIZED,
        "Unauthorized",
        Headers({"Content-Type": "text/plain; charset=utf-8", "Content-Length": str(len(body))}),
        body,
    )


def install(port: int, token: str | None = None, page=None) -> None:
    """Wrap the websockets server that will listen on ``port`` (call before viser starts it): with a
    token every request must carry it; with a page (:class:`scanqc.app.ui.page.Page`) ``/`` is that page."""
    import websockets.asyncio.server as wss

    original = getattr(wss.serve, "_scanqc_original", wss.serve)

    def serve(handler, host=None, port_=None, *args, process_request=None, **kwargs):
        if port_ != port:
            return original(handler, host, port_, *args, process_request=process_request, **kwargs)

        def wrapped(connection, request):
            refused = check(request, token) if token else None
            if refused is not None:
                return refused
            own = page.response(request) if page is not None else None
            if own is not None:
                return own
            return None if process_request is None else process_request(connection, request)

        return original(handler, host, port_, *args, process_request=wrapped, **kwargs)

    serve._scanqc_original = original  # type: ignore[attr-defined]
    wss.serve = serve
