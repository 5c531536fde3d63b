"""The UI server side: one :class:`~scanqc.app.ui.workspace.Workspace` per browser tab of a viser server."""

from __future__ import annotations

import atexit
import shutil
import tempfile
import threading
from pathlib import Path

import numpy as np

from scanqc.app.ui.state import DISPLAY_POINTS


class UiApp:
    """Builds a workspace for every browser tab of one viser server; a closed tab's files go with it."""

    def __init__(
        self,
        server,
        *,
        demo: bool = False,
        max_upload_mb: float = 512.0,
        work_dir: str | None = None,
        production_dir: str | None = None,
        data_roots=(),
        uploads=None,
        display_points: int | None = None,
    ):
        self.server = server
        self.uploads = uploads  # (scanqc.app.uploads.UploadInbox, the API's port): the page uploads over HTTP
        self.demo = demo
        self.data_roots = tuple(Path(r).resolve() for r in data_roots)  # where "Open path" may read
        self.max_upload_bytes = int(max_upload_mb * 1024 * 1024)
        self.display_points = int(display_points or DISPLAY_POINTS)  # points of a scan sent to the page
        self.work_dir = Path(work_dir or tempfile.mkdtemp(prefix="scanqc-ui-"))
        # plans saved from the UI and their results: kept across restarts (the tabs' uploads are not)
        self.production_dir = Path(production_dir) if production_dir else _default_production_dir()
        atexit.register(self.close)
        self.workspaces: dict = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self._warming = threading.Thread(target=_warm_up, name="scanqc-warm-up", daemon=True)
        self._warming.start()

    def _connect(self, client) -> None:
        from scanqc.app.ui.workspace import Workspace

        ws = Workspace(self, client)
        with self._lock:
            self.workspaces[client.client_id] = ws
        if self.demo:
            ws.load_demo()

    def allowed(self, path: str) -> Path:
        """The path, resolved, when it lies under a data root; the same refusal whether or not it exists."""
        from scanqc.registration import ParameterError

        if not self.data_roots:
            raise ParameterError("Open path is off on this server (start it with --data-root FOLDER to allow one)")
        p = Path(path).expanduser()
        p = (self.data_roots[0] / p if not p.is_absolute() else p).resolve()
        if not any(p.is_relative_to(r) for r in self.data_roots):
            raise ParameterError("Open path reads only under " + ", ".join(str(r) for r in self.data_roots))
        return p

    def wait_warm(self, timeout: float = 120.0) -> None:
        """Until the warm-up has ended (a few seconds after the server starts): a tab's jobs wait for it, so
        that its first inspection does not share the cores (or Open3D's first calls) with the warm-up's."""
        warming = getattr(self, "_warming", None)
        if warming is not None and warming is not threading.current_thread():
            warming.join(timeout=timeout)

    def close(self) -> None:
        """Remove every tab's uploads and reports (the server is stopping), then let the warm-up end: an
        interpreter that exits while it is inside Open3D's or LLVM's start-up aborts (C++ threads)."""
        shutil.rmtree(self.work_dir, ignore_errors=True)
        self.wait_warm(timeout=60)

    def _disconnect(self, client) -> None:
        with self._lock:
            ws = self.workspaces.pop(client.client_id, None)
        if ws is not None:
            ws.close()
            shutil.rmtree(ws.dir, ignore_errors=True)


def _warm_up() -> None:
    """Import the library's pipeline and load its compiled kernels while the first files are still being
    opened, so the tab's first inspection does not pay for them (about a second on this machine)."""
    try:
        import scanqc.registration.inspection.pipeline  # noqa: F401
        from scanqc.registration.kernels.o3d import o3d
        from scanqc.registration.warm import warm

        o3d()
        warm()
        _warm_inspection()
    except Exception:
        pass


def _warm_inspection():
    """One small inspection (4,000 points on an L-shaped block, no features, the scan turned and moved off the
    CAD so that the global alignment runs: a scan already on the CAD would skip it): the first calls into
    Open3D's FPFH, RANSAC and normals, the KD-trees and the surface's kernels are paid here, not by the
    tab's first inspection."""
    import trimesh

    from scanqc.registration import InspectConfig, Mesh, inspect
    from scanqc.registration.inspection.statistics import Tolerance
    from scanqc.registration.transforms import apply, make_transform

    block = trimesh.util.concatenate(
        [
            trimesh.creation.box((40.0, 20.0, 10.0)),
            trimesh.creation.box(
                (10.0, 10.0, 10.0), transform=trimesh.transformations.translation_matrix((15.0, 5.0, 10.0))
            ),
        ]
    )
    points, _ = trimesh.sample.sample_surface(block, 4000, seed=0)
    c, s = np.cos(np.radians(40.0)), np.sin(np.radians(40.0))
    moved = apply(
        make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), (30.0, -20.0, 15.0)),
        np.asarray(points, dtype=np.float64),
    )
    return inspect(
        moved,
        Mesh(np.asarray(block.vertices, float), np.asarray(block.faces)),
        config=InspectConfig(Tolerance.symmetric(0.1), features=False),
    )


def _default_production_dir() -> Path:
    from scanqc.app.api.app import default_data_dir

    return Path(default_data_dir()) / "ui-production"
