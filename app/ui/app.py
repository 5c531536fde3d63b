"""The UI server side: one :class:`~app.ui.workspace.Workspace` per browser tab of a viser server."""

from __future__ import annotations

import shutil
import tempfile
import threading
from pathlib import Path


class UiApp:
    """Builds a workspace for every browser tab of one viser server; a closed tab's files go with it."""

    def __init__(self, server, *, demo: bool = False, max_upload_mb: float = 512.0, work_dir: str | None = None):
        self.server = server
        self.demo = demo
        self.max_upload_bytes = int(max_upload_mb * 1024 * 1024)
        self.work_dir = Path(work_dir or tempfile.mkdtemp(prefix="scanqc-ui-"))
        self.workspaces: dict = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _connect(self, client) -> None:
        from .workspace import Workspace

        ws = Workspace(self, client)
        with self._lock:
            self.workspaces[client.client_id] = ws
        if self.demo:
            ws.load_demo()

    def _disconnect(self, client) -> None:
        with self._lock:
            ws = self.workspaces.pop(client.client_id, None)
        if ws is not None:
            shutil.rmtree(ws.dir, ignore_errors=True)
