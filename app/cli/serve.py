"""`scanqc serve` (the web UI and the REST API in one process) and `scanqc api` (the API alone)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from scanqc.app.cli.common import fail_input


def _url_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "") else (f"[{host}]" if ":" in host else host)


def _check_options(port: int, api_port: int, max_upload_mb: float, display_points: int) -> None:
    if port == api_port:
        raise ValueError("--port and --api-port must differ")
    if not 0 < max_upload_mb <= 1_000_000:
        raise ValueError("--max-upload-mb must be in (0, 1000000]")
    if not 1_000 <= display_points <= 5_000_000:
        raise ValueError(f"--display-points must be in [1000, 5000000], got {display_points}")


def serve(
    demo: bool = typer.Option(
        False, "--demo", help="Load the bundled samples: a scan and its CAD (inspected), and two scans to stitch."
    ),
    host: str = typer.Option("127.0.0.1", "--host", help="Interface to bind (loopback unless you say otherwise)."),
    port: int = typer.Option(8080, "--port", help="Web UI port."),
    api_port: int = typer.Option(8000, "--api-port", help="REST API port."),
    max_upload_mb: float = typer.Option(
        512.0, "--max-upload-mb", help="Largest file accepted from the browser or the API."
    ),
    token: str | None = typer.Option(
        None, "--token", help="API token (or $SCANQC_API_TOKEN); required when --host is not loopback."
    ),
    data_dir: Path | None = typer.Option(
        None, "--data-dir", help="API jobs database and files (default: ~/.local/share/scanqc)."
    ),
    data_root: list[Path] | None = typer.Option(
        None,
        "--data-root",
        help="A folder the UI's 'Open path' may read from "
        "(repeatable; default: the working folder on loopback, none beyond it).",
    ),
    display_points: int = typer.Option(
        100_000,
        "--display-points",
        help="Points of a scan sent to the browser at once "
        "(a seeded subset; closer views fill in the scan's own). More look denser on a "
        "good GPU; a software-rendered page slows with them.",
    ),
) -> None:
    """Start the web UI (viser) and the REST API in one process; prints both URLs. Beyond loopback both
    need the token (the browser passes it once: /?token=...)."""
    import os

    from scanqc.app.api.app import LOOPBACK
    from scanqc.app.serve import PortBusy, check_port, start_api, start_ui, stop_on_sigterm, wait_forever
    from scanqc.app.uploads import UploadInbox

    stop = stop_on_sigterm()
    token = token or os.environ.get("SCANQC_API_TOKEN")
    roots = list(data_root) if data_root else ([Path.cwd()] if host in LOOPBACK else [])
    try:
        _check_options(port, api_port, max_upload_mb, display_points)
        check_port(host, port, "UI")
        check_port(host, api_port, "API")
        inbox = UploadInbox(int(max_upload_mb * 2**20), ui_port=port)  # the page's uploads, over HTTP to the API's port
        api = start_api(
            host,
            api_port,
            max_upload_mb=max_upload_mb,
            host=host,
            token=token,
            data_dir=None if data_dir is None else str(data_dir),
            ui_inbox=inbox,
        )
        ui_server, ui = start_ui(
            host,
            port,
            demo=demo,
            max_upload_mb=max_upload_mb,
            token=token,
            data_roots=roots,
            production_dir=None if data_dir is None else str(Path(data_dir) / "ui-production"),
            inbox=inbox,
            api_port=api_port,
            display_points=display_points,
        )
    except (PortBusy, ValueError, OSError) as exc:
        fail_input(str(exc))
    typer.echo(f"ScanQC UI:  http://{_url_host(host)}:{port}" + ("/?token=<your token>" if token else ""))
    typer.echo(f"ScanQC API: http://{_url_host(host)}:{api_port}/docs")
    sys.stdout.flush()
    try:
        wait_forever(stop)
    finally:
        ui_server.stop()
        ui.close()
        api.should_exit = True


def api(
    host: str = typer.Option("127.0.0.1", "--host", help="Interface to bind (loopback unless you say otherwise)."),
    port: int = typer.Option(8000, "--port", help="REST API port."),
    max_upload_mb: float = typer.Option(512.0, "--max-upload-mb", help="Largest upload accepted."),
    token: str | None = typer.Option(
        None, "--token", help="API token (or $SCANQC_API_TOKEN); required when --host is not loopback."
    ),
    data_dir: Path | None = typer.Option(
        None, "--data-dir", help="Jobs database and files (default: ~/.local/share/scanqc)."
    ),
    engine: str = typer.Option(
        "local",
        "--engine",
        help="Where jobs run: local (worker processes) or ray (one task per job "
        "on a Ray cluster; the data folder must be on storage its nodes share).",
    ),
    ray_address: str | None = typer.Option(
        None,
        "--ray-address",
        help="With --engine ray: an existing cluster (auto, "
        "ray://host:port); default: a local one started with the server.",
    ),
    ray_ship: bool = typer.Option(
        False,
        "--ray-ship",
        help="With --engine ray: send each job's uploads and bring its "
        "outputs back through Ray's object store (nodes that do not share the data folder; "
        "progress then shows when a job ends).",
    ),
) -> None:
    """Start the REST API alone (OpenAPI docs at /docs)."""
    from scanqc.app.serve import PortBusy, check_port, start_api, stop_on_sigterm, wait_forever

    if engine not in ("local", "ray"):
        fail_input(f"--engine must be local or ray, got {engine!r}")
    stop = stop_on_sigterm()
    try:
        check_port(host, port, "API")
        server = start_api(
            host,
            port,
            max_upload_mb=max_upload_mb,
            host=host,
            token=token,
            data_dir=None if data_dir is None else str(data_dir),
            engine=engine,
            ray_address=ray_address,
            ray_ship=ray_ship,
        )
    except (PortBusy, ValueError, OSError) as exc:
        fail_input(str(exc))
    typer.echo(f"ScanQC API: http://{_url_host(host)}:{port}/docs")
    sys.stdout.flush()
    wait_forever(stop)
    server.should_exit = True
