"""`scanqc serve`: the viser UI and the REST API in one process; `scanqc api`: the API alone."""

from __future__ import annotations

import socket
import threading
import time


class PortBusy(Exception):
    pass


def check_port(host: str, port: int, what: str) -> None:
    """Refuse a busy port up front (viser would silently move to the next one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise PortBusy(f"{what} port {port} on {host} is not free ({exc.strerror or exc})") from None


def start_api(bind: str, port: int, **settings):
    """Run the FastAPI app with uvicorn on a background thread; returns the uvicorn server."""
    import uvicorn

    from scanqc.app.api.app import create_app

    config = uvicorn.Config(create_app(**settings), host=bind, port=port, log_level="warning", access_log=False)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="scanqc-api", daemon=True)
    thread.start()
    for _ in range(200):
        if server.started:
            return server
        if not thread.is_alive():
            raise PortBusy(f"API could not start on {bind}:{port}")
        time.sleep(0.05)
    raise PortBusy(f"API did not start on {bind}:{port} within 10 s")


def start_ui(
    host: str,
    port: int,
    *,
    demo: bool,
    max_upload_mb: float,
    token: str | None = None,
    data_roots=(),
    production_dir: str | None = None,
    inbox=None,
    api_port: int | None = None,
    display_points: int | None = None,
):
    """The viser UI; with a token every page and websocket request must carry it (see scanqc.app.ui.gate);
    with an upload inbox (:mod:`scanqc.app.uploads`) and the API's port the page uploads over HTTP."""
    import viser

    from scanqc.app.ui.app import UiApp
    from scanqc.app.ui.gate import install
    from scanqc.app.ui.page import Page

    if token or inbox is not None:
        install(port, token, Page() if inbox is not None else None)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    if server.get_port() != port:  # viser took another port: refuse, as the user asked for this one
        server.stop()
        raise PortBusy(f"UI port {port} on {host} is not free")
    ui = UiApp(
        server,
        demo=demo,
        max_upload_mb=max_upload_mb,
        data_roots=data_roots,
        production_dir=production_dir,
        uploads=None if inbox is None else (inbox, api_port),
        display_points=display_points,
    )
    return server, ui


def stop_on_sigterm() -> threading.Event:
    """An event SIGTERM sets, installed before the server starts or says where it listens: a SIGTERM
    that comes at once (a supervisor, a test) runs the caller's cleanup instead of killing the process."""
    import signal

    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return stop


def wait_forever(stop: threading.Event) -> None:
    """Until Ctrl-C or `stop` is set (then the caller's cleanup runs: no temporary folder outlives the server)."""
    try:
        while not stop.wait(1.0):
            pass
    except KeyboardInterrupt:
        pass
