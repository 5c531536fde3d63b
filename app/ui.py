"""The web UI (viser): load, stitch, align, inspect and export in the browser.

Thin by design: every computation is a ``registration`` function (load, align, stitch, inspect,
rejudge, fit_rigid, pick_point) or a report writer; this module holds the scene, the controls and
the per-tab state.

- One :class:`Workspace` per browser tab (viser client): its own items, history, inspection and
  job. viser runs callbacks on a thread pool, so a workspace's state is guarded by its lock and
  long work runs on one worker thread per workspace, reporting through a progress bar.
- Metrology precision: positions go to the browser as float32 relative to one world origin per
  workspace (viser's default float16 would round 523.7 to 523.5); items are displayed through a
  node transform, so moving an item never resends its points. Large clouds are subsampled for
  display only; computations use every point.
"""

from __future__ import annotations

import io
import logging
import re
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

DISPLAY_POINTS = 200_000  # points sent to the browser per item (computations use all)
SCAN_COLORS = [(66, 135, 245), (245, 158, 66), (92, 184, 92), (217, 83, 79), (153, 102, 204), (91, 192, 222),
               (240, 173, 78), (128, 128, 128)]
CAD_COLOR = (190, 190, 196)


def _wxyz(R: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(R).wxyz


def _matrix(wxyz, position) -> np.ndarray:
    import viser.transforms as vtf

    T = np.eye(4)
    T[:3, :3] = vtf.SO3(np.asarray(wxyz, dtype=np.float64)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T


def safe_filename(name: str) -> str:
    """A file name that cannot choose a path: the base name's letters, digits, dot, dash, underscore."""
    base = Path(str(name).replace("\\", "/")).name
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", base).lstrip(".") or "upload"
    return base[:120]


@dataclass(eq=False)
class Item:
    """A loaded scan or mesh. ``T`` maps its file coordinates into the workspace world."""

    id: str
    name: str
    kind: str  # "scan" | "cad" | "mesh" (a fused result)
    cloud: object | None  # registration.PointCloud
    mesh: object | None  # registration.Mesh
    path: str
    origin: np.ndarray  # local origin of the item's own coordinates
    T: np.ndarray = field(default_factory=lambda: np.eye(4))
    color: tuple = (128, 128, 128)
    point_size: float = 1.0
    visible: bool = True
    display_idx: np.ndarray | None = None
    heat: np.ndarray | None = None  # per displayed point RGB (uint8) when showing deviations
    node: object = None
    geom: object = None
    gui: list = field(default_factory=list)

    @property
    def points(self) -> np.ndarray:
        """Full-resolution points in the item's file frame (mesh: its vertices)."""
        return self.cloud.points if self.cloud is not None else self.mesh.vertices

    def world_points(self) -> np.ndarray:
        from registration.transforms import apply

        return apply(self.T, self.points)


class UiApp:
    """Builds a workspace for every browser tab of one viser server."""

    def __init__(self, server, *, demo: bool = False, max_upload_mb: float = 512.0, work_dir: str | None = None):
        self.server = server
        self.demo = demo
        self.max_upload_bytes = int(max_upload_mb * 1024 * 1024)
        self.work_dir = Path(work_dir or tempfile.mkdtemp(prefix="scanqc-ui-"))
        self.workspaces: dict[int, Workspace] = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _connect(self, client) -> None:
        ws = Workspace(self, client)
        with self._lock:
            self.workspaces[client.client_id] = ws
        if self.demo:
            ws.load_demo()

    def _disconnect(self, client) -> None:
        import shutil

        with self._lock:
            ws = self.workspaces.pop(client.client_id, None)
        if ws is not None:  # the tab's uploads and report files go with it
            shutil.rmtree(ws.dir, ignore_errors=True)


class Workspace:
    """One browser tab's work: items, undo history, the current inspection and its callouts."""

    def __init__(self, app: UiApp, client) -> None:
        self.app = app
        self.client = client
        self.lock = threading.RLock()
        self.items: dict[str, Item] = {}
        self.history: list[list[tuple[str, np.ndarray]]] = []
        self.world_origin: np.ndarray | None = None
        self.job: threading.Thread | None = None
        self.inspection = None  # registration.inspect.InspectionResult
        self.inspection_items: tuple[str, str] | None = None
        self.callouts: list[dict] = []
        self.callout_nodes: list = []
        self.pairs: list[tuple[np.ndarray, np.ndarray | None]] = []
        self.pair_nodes: list = []
        self.gizmo = None
        self.dir = app.work_dir / f"tab-{client.client_id}-{uuid.uuid4().hex[:8]}"
        self.dir.mkdir(parents=True, exist_ok=True)
        self._build_gui()
        client.scene.on_click()(self._on_click)
        self._refuse_large_uploads_early()

    def _refuse_large_uploads_early(self) -> None:
        """Drop an over-limit upload when its first message declares the size, so its bytes are never
        buffered (viser 1.1 internals; without them the limit is checked after the transfer)."""
        from viser import _messages

        gui = self.client.gui
        states = getattr(gui, "_current_file_upload_states", None)
        iface = getattr(gui, "_websock_interface", None)
        if states is None or iface is None:
            return

        def on_start(client_id, message) -> None:
            size = int(getattr(message, "size_bytes", 0) or 0)
            if size > self.app.max_upload_bytes and states.pop(message.transfer_uuid, None) is not None:
                self.notify("Upload refused", f"{message.filename} is {size / 2**20:.0f} MB; the limit is "
                            f"{self.app.max_upload_bytes / 2**20:.0f} MB", error=True)

        iface.register_handler(_messages.FileTransferStartUpload, on_start)

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        g = self.client.gui
        g.configure_theme(control_layout="fixed", control_width="large", show_share_button=False, brand_color=(20, 110, 180))
        g.add_markdown("## ScanQC")
        self.status = g.add_markdown("Load scans and CAD files to begin.")
        self.progress = g.add_progress_bar(0.0, visible=False)
        tabs = g.add_tab_group()
        with tabs.add_tab("Inspect"):
            self.scan_sel = g.add_dropdown("Scan", options=["-"], initial_value="-")
            self.cad_sel = g.add_dropdown("CAD", options=["-"], initial_value="-")
            units = ["auto", "mm", "cm", "m", "inch", "ft", "um"]
            self.scan_units = g.add_dropdown("Scan units", options=units, initial_value="auto")
            self.cad_units = g.add_dropdown("CAD units", options=units, initial_value="auto")
            self.tol = g.add_number("Tolerance +/-", initial_value=0.1, min=1e-9, step=0.001)
            self.pass_pct = g.add_number("Pass at % within", initial_value=99.5, min=0.1, max=100.0, step=0.1)
            g.add_button("Run inspection").on_click(lambda e: self._guard(self._inspect))
            self.range = g.add_number("Colour range +/-", initial_value=0.2, min=1e-9, step=0.001)
            self.tol.on_update(lambda e: self._guard(self._rejudge))
            self.pass_pct.on_update(lambda e: self._guard(self._rejudge))
            self.range.on_update(lambda e: self._guard(self._recolor))
            self.verdict = g.add_markdown("")
            self.colorbar = g.add_image(np.full((24, 256, 3), 255, np.uint8), label="deviation", visible=False)
            self.hist = g.add_plotly(_histogram(np.zeros(1), self._tolerance(), 0.2), aspect=0.8, visible=False)
            self.callout_info = g.add_markdown("")
        with tabs.add_tab("Align"):
            self.moving = g.add_dropdown("Moving", options=["-"], initial_value="-")
            self.fixed = g.add_dropdown("Fixed", options=["-"], initial_value="-")
            g.add_button("Auto align (global + ICP)").on_click(lambda e: self._guard(lambda: self._align(refine_only=False)))
            g.add_button("Refine from current pose (ICP)").on_click(lambda e: self._guard(lambda: self._align(refine_only=True)))
            self.gizmo_box = g.add_checkbox("Move with gizmo", initial_value=False)
            self.gizmo_box.on_update(lambda e: self._guard(self._toggle_gizmo))
            g.add_markdown("Pick pairs: set *Click action* to *pick pair*, click a point on Moving, then the same spot on Fixed; three or more pairs.")
            g.add_button("Align from picked pairs").on_click(lambda e: self._guard(self._align_pairs))
            g.add_button("Clear pairs").on_click(lambda e: self._guard(self._clear_pairs))
            g.add_button("Undo").on_click(lambda e: self._guard(self._undo))
            self.align_info = g.add_markdown("")
        with tabs.add_tab("Stitch"):
            g.add_markdown("Stitches every **visible scan** (pairs, pose graph, multi-view ICP) in the first one's frame.")
            self.fuse = g.add_dropdown("Fusion", options=["tsdf", "poisson", "none"], initial_value="tsdf")
            g.add_button("Stitch visible scans").on_click(lambda e: self._guard(self._stitch))
            self.stitch_info = g.add_markdown("")
        with tabs.add_tab("Files"):
            self.upload = g.add_upload_button("Upload scan or CAD", hint=f"up to {self.app.max_upload_bytes // 2**20} MB")
            self.upload.on_upload(lambda e: self._guard(self._on_upload))
            self.path_text = g.add_text("Path on server", initial_value="")
            g.add_button("Open path").on_click(lambda e: self._guard(self._open_path))
            g.add_button("Frame all").on_click(lambda e: self._guard(self.frame_view))
            self.items_folder = g.add_folder("Loaded items")
        with tabs.add_tab("Export"):
            g.add_markdown("Reports of the current inspection (with its callouts).")
            for label, key in (("Download report.html", "html"), ("Download report.pdf", "pdf"),
                               ("Download deviations.csv", "csv"), ("Download deviation.ply", "ply")):
                g.add_button(label).on_click(lambda e, k=key: self._guard(lambda: self._download(k)))
        self.click_mode = g.add_dropdown("Click action", options=["none", "callout", "pick pair"], initial_value="callout")

    def _guard(self, fn) -> None:
        """Run a UI action: expected errors become a notification, nothing propagates."""
        from registration import ScanQCError

        try:
            fn()
        except ScanQCError as exc:
            self.notify("Cannot do that", str(exc), error=True)
        except Exception as exc:  # noqa: BLE001 - a UI callback must never die silently
            log.exception("UI action failed")
            self.notify("Unexpected error", f"{type(exc).__name__}: {exc}", error=True)

    def notify(self, title: str, body: str, *, error: bool = False) -> None:
        self.client.add_notification(title, body, auto_close_seconds=None if error else 6.0,
                                     color="red" if error else None)
        self.status.content = f"**{title}**: {body}"

    def say(self, stage: str, fraction: float, message: str) -> None:
        """Progress callback from the library (any thread)."""
        self.progress.visible = True
        self.progress.value = float(np.clip(100.0 * fraction, 0, 100))
        self.status.content = f"*{stage}*: {message}"

    def run_job(self, label: str, work) -> None:
        """Run ``work()`` off the event loop, one job per tab at a time."""
        with self.lock:
            if self.job is not None and self.job.is_alive():
                self.notify("Busy", "another job of this tab is still running")
                return

            def target():
                t0 = time.perf_counter()
                self.say(label, 0.0, "starting")
                try:
                    self._guard(work)
                finally:
                    self.progress.value = 100.0
                    self.progress.visible = False
                    log.info("%s took %.2f s", label, time.perf_counter() - t0)

            self.job = threading.Thread(target=target, name=f"scanqc-{label}", daemon=True)
            self.job.start()

    # ------------------------------------------------------------------ items
    def add_geometry(self, geom, *, name: str, path: str = "", kind: str | None = None, T=None) -> Item:
        from registration import Mesh
        from registration.preprocess import local_origin

        with self.lock:
            is_mesh = isinstance(geom, Mesh)
            kind = kind or ("cad" if is_mesh else "scan")
            pts = geom.vertices if is_mesh else geom.points
            origin = local_origin(pts)
            if self.world_origin is None:
                self.world_origin = origin.copy()
            n_scans = sum(1 for it in self.items.values() if it.kind == "scan")
            item = Item(
                uuid.uuid4().hex[:8], self._unique(name), kind, None if is_mesh else geom, geom if is_mesh else None, path,
                origin, np.eye(4) if T is None else np.asarray(T, dtype=np.float64),
                CAD_COLOR if is_mesh else SCAN_COLORS[n_scans % len(SCAN_COLORS)],
            )
            if not is_mesh:
                n = len(geom.points)
                item.display_idx = np.arange(n) if n <= DISPLAY_POINTS else np.sort(
                    np.random.default_rng(0).choice(n, DISPLAY_POINTS, replace=False))
                spacing = _spacing_hint(geom.points)
                item.point_size = float(spacing * 1.5)
            self.items[item.id] = item
            self._draw(item)
            self._item_gui(item)
            self._refresh_selectors()
        return item

    def _unique(self, name: str) -> str:
        names = {it.name for it in self.items.values()}
        if name not in names:
            return name
        k = 2
        while f"{name} ({k})" in names:
            k += 1
        return f"{name} ({k})"

    def _display_T(self, item: Item) -> np.ndarray:
        from registration.transforms import translation

        return translation(-self.world_origin) @ item.T @ translation(item.origin)

    def _draw(self, item: Item) -> None:
        scene = self.client.scene
        D = self._display_T(item)
        item.node = scene.add_frame(f"/items/{item.id}", show_axes=False, wxyz=_wxyz(D[:3, :3]), position=D[:3, 3])
        self._draw_geom(item)

    def _draw_geom(self, item: Item) -> None:
        scene = self.client.scene
        if item.mesh is not None:
            V = (item.mesh.vertices - item.origin).astype(np.float32)
            item.geom = scene.add_mesh_simple(f"/items/{item.id}/geom", V, item.mesh.faces.astype(np.uint32),
                                              color=item.color, side="double", visible=item.visible)
        else:
            P = (item.cloud.points[item.display_idx] - item.origin).astype(np.float32)
            colors = item.heat if item.heat is not None else np.asarray(item.color, np.uint8)
            item.geom = scene.add_point_cloud(f"/items/{item.id}/geom", P, colors, point_size=item.point_size,
                                              precision="float32", point_shape="circle", visible=item.visible)

    def _move(self, item: Item, T: np.ndarray) -> None:
        item.T = np.asarray(T, dtype=np.float64)
        D = self._display_T(item)
        item.node.wxyz = _wxyz(D[:3, :3])
        item.node.position = D[:3, 3]

    def _item_gui(self, item: Item) -> None:
        g = self.client.gui
        with self.items_folder:
            folder = g.add_folder(f"{item.name} [{item.kind}]")
        with folder:
            n = len(item.points)
            g.add_markdown(f"{n:,} {'vertices' if item.mesh is not None else 'points'}"
                           + ("" if item.display_idx is None or len(item.display_idx) == n else f", {len(item.display_idx):,} shown"))
            vis = g.add_checkbox("Visible", initial_value=True)
            col = g.add_rgb("Colour", initial_value=item.color)
            handles = [vis, col]
            if item.cloud is not None:
                size = g.add_slider("Point size", min=item.point_size / 10, max=item.point_size * 10,
                                    step=item.point_size / 10, initial_value=item.point_size)
                size.on_update(lambda e: self._guard(lambda: self._set_size(item, size.value)))
                handles.append(size)
            rm = g.add_button("Remove", color="red")
        vis.on_update(lambda e: self._guard(lambda: self._set_visible(item, vis.value)))
        col.on_update(lambda e: self._guard(lambda: self._set_color(item, col.value)))
        rm.on_click(lambda e: self._guard(lambda: self.remove(item.id)))
        item.gui = [folder, *handles, rm]

    def _set_visible(self, item: Item, v: bool) -> None:
        item.visible = bool(v)
        item.geom.visible = item.visible

    def _set_color(self, item: Item, rgb) -> None:
        item.color = tuple(int(c) for c in rgb)
        if item.heat is None:
            self._draw_geom(item)

    def _set_size(self, item: Item, size: float) -> None:
        item.point_size = float(size)
        item.geom.point_size = item.point_size

    def remove(self, item_id: str) -> None:
        with self.lock:
            item = self.items.pop(item_id, None)
            if item is None:
                return
            item.node.remove()
            item.gui[0].remove()
            self.history = [[c for c in step if c[0] != item_id] for step in self.history]
            self.history = [s for s in self.history if s]
            if self.inspection_items and item_id in self.inspection_items:
                self._clear_inspection()
            self._refresh_selectors()

    def _refresh_selectors(self) -> None:
        names = [it.name for it in self.items.values()]
        scans = [it.name for it in self.items.values() if it.cloud is not None]
        cads = [it.name for it in self.items.values() if it.mesh is not None]
        for dd, opts in ((self.moving, names), (self.fixed, names), (self.scan_sel, scans), (self.cad_sel, cads)):
            opts = opts or ["-"]
            cur = dd.value
            dd.options = opts
            if cur in opts:
                dd.value = cur
        if len(names) >= 2 and self.moving.value == self.fixed.value:
            self.moving.value, self.fixed.value = names[-1], names[0]

    def by_name(self, name: str) -> Item:
        from registration import ParameterError

        for it in self.items.values():
            if it.name == name:
                return it
        raise ParameterError(f"no loaded item named {name!r}")

    # ------------------------------------------------------------------ loading
    def load_file(self, path: str, *, name: str | None = None) -> Item:
        from registration import load

        geom = load(path)
        return self.add_geometry(geom, name=name or Path(path).name, path=str(path))

    def _on_upload(self) -> None:
        f = self.upload.value
        if not f.name:
            return
        size = len(f.content)
        if size > self.app.max_upload_bytes:
            self.notify("Upload refused", f"{f.name} is {size / 2**20:.0f} MB; the limit is {self.app.max_upload_bytes / 2**20:.0f} MB",
                        error=True)
            return
        dest = self.dir / f"{uuid.uuid4().hex[:8]}-{safe_filename(f.name)}"
        dest.write_bytes(f.content)
        name = safe_filename(f.name)
        self.run_job("load", lambda: self._loaded(self.load_file(str(dest), name=name)))

    def _open_path(self) -> None:
        path = self.path_text.value.strip()
        if not path:
            self.notify("No path", "type a file path on the server first", error=True)
            return
        self.run_job("load", lambda: self._loaded(self.load_file(path)))

    def _loaded(self, item: Item) -> None:
        self.notify("Loaded", f"{item.name}: {len(item.points):,} {'vertices' if item.mesh is not None else 'points'}")
        self.frame_view()

    def load_demo(self) -> None:
        """The bundled samples: the featuretype part's scan and CAD (inspected at once), and two bunny
        scans to stitch (hidden until asked for)."""
        from .paths import sample

        def work():
            cad = self.load_file(str(sample("cad/featuretype.STL")))
            scan = self.load_file(str(sample("scans/featuretype_scan.ply")))
            for nm in ("bun000.ply", "bun045.ply"):
                it = self.load_file(str(sample(f"bunny/{nm}")))
                self._set_visible(it, False)
                it.gui[1].value = False
            self.scan_sel.value, self.cad_sel.value = scan.name, cad.name
            self.scan_units.value = self.cad_units.value = "inch"
            self.tol.value, self.range.value = 0.004, 0.008
            self._inspect_now()

        self.run_job("demo", work)

    def frame_view(self, items: list[Item] | None = None) -> None:
        items = items or [it for it in self.items.values() if it.visible]
        if not items or self.world_origin is None:
            return
        P = np.vstack([it.world_points()[:: max(1, len(it.points) // 5000)] for it in items]) - self.world_origin
        c = 0.5 * (P.min(0) + P.max(0))
        r = float(np.linalg.norm(np.ptp(P, axis=0))) or 1.0
        cam = self.client.camera
        with self.client.atomic():  # position first: viser moves look_at along with a new position
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = c + np.array([0.6, -1.0, 0.7]) / np.linalg.norm([0.6, -1.0, 0.7]) * 1.15 * r
            cam.look_at = c

    # ------------------------------------------------------------------ alignment
    def _push(self, changes: list[tuple[str, np.ndarray]]) -> None:
        self.history.append([(i, T.copy()) for i, T in changes])
        del self.history[:-50]

    def _undo(self) -> None:
        with self.lock:
            if not self.history:
                self.notify("Nothing to undo", "no alignment step recorded")
                return
            step = self.history.pop()
            for item_id, T in step:
                if item_id in self.items:
                    self._move(self.items[item_id], T)
            self.align_info.content = f"Undid one step ({len(step)} item(s)); {len(self.history)} left."

    def _pair_items(self) -> tuple[Item, Item]:
        from registration import ParameterError

        mv, fx = self.by_name(self.moving.value), self.by_name(self.fixed.value)
        if mv is fx:
            raise ParameterError("Moving and Fixed must be different items")
        return mv, fx

    def _align(self, *, refine_only: bool) -> None:
        from registration import align
        from registration.transforms import invert

        mv, fx = self._pair_items()

        def work():
            src = mv.cloud if mv.cloud is not None else mv.mesh
            tgt = fx.cloud if fx.cloud is not None else fx.mesh
            T_init = invert(fx.T) @ mv.T if refine_only else None
            r = align(src, tgt, T_init=T_init, on_progress=self.say)
            lines = [f"**{r.status.upper()}** {mv.name} -> {fx.name}: {r.reason}",
                     f"fitness {r.fitness:.3f}, inlier RMSE {r.inlier_rmse:.4g}, overlap {r.overlap:.3f}, {r.timings['total_s']:.2f} s"]
            if r.ok:
                with self.lock:
                    self._push([(mv.id, mv.T)])
                    self._move(mv, fx.T @ r.T_target_source)
            else:
                lines.append("Pose left unchanged: pre-align with the gizmo or picked pairs, then *Refine*.")
            self.align_info.content = "\n\n".join(lines)
            self.notify("Alignment " + r.status, r.reason, error=not r.ok)

        self.run_job("align", work)

    def _toggle_gizmo(self) -> None:
        with self.lock:
            if self.gizmo is not None:
                self.gizmo.remove()
                self.gizmo = None
            if not self.gizmo_box.value:
                return
            item = self.by_name(self.moving.value)
            D = self._display_T(item)
            scale = 0.3 * float(np.linalg.norm(np.ptp(item.points, axis=0)))
            self.gizmo = self.client.scene.add_transform_controls(
                "/gizmo", scale=scale, wxyz=_wxyz(D[:3, :3]), position=D[:3, 3], depth_test=False)
            start: dict = {}

            @self.gizmo.on_update
            def _(event) -> None:
                from registration.transforms import translation

                with self.lock:
                    if event.phase == "start":
                        start["T"] = item.T.copy()
                    D2 = _matrix(event.target.wxyz, event.target.position)
                    T = translation(self.world_origin) @ D2 @ translation(-item.origin)
                    self._move(item, T)
                    if event.phase == "end" and "T" in start:
                        self._push([(item.id, start.pop("T"))])

    def _on_click(self, event) -> None:
        mode = self.click_mode.value
        if mode == "none" or self.world_origin is None:
            return
        self._guard(lambda: (self._place_callout if mode == "callout" else self._pick_pair)(event))

    def _ray_pick(self, item: Item, event) -> np.ndarray | None:
        """The world point of ``item`` under the click ray (full resolution), or None."""
        from registration.geometry import pick_point

        W = item.world_points()
        o = np.asarray(event.ray_origin) + self.world_origin
        diag = float(np.linalg.norm(np.ptp(W, axis=0)))
        k = pick_point(W, o, event.ray_direction, radius=max(0.006 * diag, 2.0 * _spacing_hint(W)))
        return None if k is None else W[k]

    def _pick_pair(self, event) -> None:
        with self.lock:
            mv, fx = self._pair_items()
            want_moving = not self.pairs or self.pairs[-1][1] is not None
            item = mv if want_moving else fx
            p = self._ray_pick(item, event)
            if p is None:
                self.notify("No point there", f"click on {item.name}")
                return
            if want_moving:
                self.pairs.append((p, None))
            else:
                self.pairs[-1] = (self.pairs[-1][0], p)
            r = 0.01 * float(np.linalg.norm(np.ptp(item.points, axis=0)))
            color = (255, 60, 60) if want_moving else (60, 200, 60)
            self.pair_nodes.append(self.client.scene.add_icosphere(
                f"/pairs/{len(self.pair_nodes)}", radius=r, color=color, position=p - self.world_origin))
            done = sum(1 for a, b in self.pairs if b is not None)
            self.align_info.content = f"{done} pair(s) picked; next: click on **{(fx if want_moving else mv).name}**."

    def _align_pairs(self) -> None:
        from registration import ParameterError
        from registration.transforms import fit_rigid

        with self.lock:
            mv, _ = self._pair_items()
            done = [(a, b) for a, b in self.pairs if b is not None]
            if len(done) < 3:
                raise ParameterError(f"pick at least 3 pairs ({len(done)} so far)")
            A = np.array([a for a, _ in done])
            B = np.array([b for _, b in done])
            Ta = fit_rigid(A, B)  # a world-frame correction taking the Moving picks onto the Fixed ones
            res = np.linalg.norm((A @ Ta[:3, :3].T + Ta[:3, 3]) - B, axis=1)
            self._push([(mv.id, mv.T)])
            self._move(mv, Ta @ mv.T)
            self._clear_pairs()
            self.align_info.content = (
                f"Aligned {mv.name} from {len(done)} pairs: residual RMS {np.sqrt(np.mean(res ** 2)):.4g}, "
                f"max {res.max():.4g}. *Refine from current pose* to finish with ICP."
            )

    def _clear_pairs(self) -> None:
        for nd in self.pair_nodes:
            nd.remove()
        self.pair_nodes, self.pairs = [], []

    # ------------------------------------------------------------------ stitching
    def _stitch(self) -> None:
        from registration import ParameterError, PointCloud, StitchConfig, stitch

        scans = [it for it in self.items.values() if it.cloud is not None and it.visible]
        if len(scans) < 2:
            raise ParameterError("make at least two scans visible to stitch them")
        fusion = self.fuse.value

        def work():
            clouds = [PointCloud(it.cloud.points, None, None, it.name, dict(it.cloud.meta)) for it in scans]
            r = stitch(clouds, names=[it.name for it in scans], config=StitchConfig(fusion=fusion), on_progress=self.say)
            lines = [f"**{r.status.upper()}**: {r.reason}"]
            with self.lock:
                base = scans[0].T  # the first scan stays where it is shown
                moved = []
                for it in scans:
                    if it.name in r.poses:
                        moved.append((it.id, it.T))
                        self._move(it, base @ r.poses[it.name])
                if moved:
                    self._push(moved)
            for s in r.scans:
                if s.status != "placed":
                    lines.append(f"- {s.name}: **{s.status}**, {s.reason}")
            kept = [e for e in r.edges if e.status == "kept"]
            lines.append(f"{len(kept)} pairs kept, {sum(e.status == 'rejected' for e in r.edges)} rejected; "
                         f"multi-view residual {r.multiview.rmse_after:.4g}" if r.multiview else "")
            for e in r.edges:
                if e.status == "rejected":
                    lines.append(f"- rejected {e.source} -> {e.target}: {e.reason}")
            lines.append(f"{r.timings['total_s']:.1f} s")
            self.stitch_info.content = "\n\n".join(x for x in lines if x)
            if r.mesh is not None:
                from registration import Mesh
                from registration.transforms import apply

                world_mesh = Mesh(apply(base, r.mesh.vertices), r.mesh.faces, f"fused ({r.mesh.name})")
                self.add_geometry(world_mesh, name=f"fused-{r.mesh.name}", kind="mesh")
            self.frame_view()
            self.notify("Stitch " + r.status, r.reason, error=r.status == "failed")

        self.run_job("stitch", work)

    # ------------------------------------------------------------------ inspection
    def _tolerance(self):
        from registration.deviation import Tolerance

        return Tolerance.symmetric(float(self.tol.value))

    def _inspect(self) -> None:
        self.run_job("inspect", self._inspect_now)

    def _inspect_now(self) -> None:
        from registration import PointCloud
        from registration.inspect import InspectConfig, inspect

        scan, cad = self.by_name(self.scan_sel.value), self.by_name(self.cad_sel.value)
        cloud = PointCloud(scan.cloud.points, None, None, scan.name)
        units = {k: (None if v == "auto" else v) for k, v in (("scan_units", self.scan_units.value), ("cad_units", self.cad_units.value))}
        cfg = InspectConfig(self._tolerance(), pass_pct=float(self.pass_pct.value), **units)
        t0 = time.perf_counter()
        r = inspect(cloud, cad.mesh, config=cfg, on_progress=self.say)
        with self.lock:
            self._clear_inspection()
            self.inspection, self.inspection_items = r, (scan.id, cad.id)
            if r.ok:
                self._push([(scan.id, scan.T)])
                self._move(scan, cad.T @ r.T_cad_scan)
            self._show_inspection()
        self.last_inspection_s = time.perf_counter() - t0
        log.info("inspection of %d points: %.2f s", len(scan.points), self.last_inspection_s)
        self.frame_view([scan, cad])
        self.notify("Inspection " + (r.verdict or "failed"), r.reason, error=not r.ok)

    def _clear_inspection(self) -> None:
        if self.inspection_items and self.inspection_items[0] in self.items:
            scan = self.items[self.inspection_items[0]]
            scan.heat = None
            self._draw_geom(scan)
        for nd in self.callout_nodes:
            nd.remove()
        self.callout_nodes, self.callouts = [], []
        self.inspection, self.inspection_items = None, None
        self.colorbar.visible = False
        self.hist.visible = False
        self.callout_info.content = ""
        self.verdict.content = ""

    def _rejudge(self) -> None:
        from registration.inspect import rejudge

        with self.lock:
            if self.inspection is None:
                return
            self.inspection = rejudge(self.inspection, self._tolerance(), pass_pct=float(self.pass_pct.value))
            self._show_inspection()

    def _recolor(self) -> None:
        with self.lock:
            if self.inspection is not None:
                self._show_inspection()

    def _show_inspection(self) -> None:
        from .report.figures import deviation_colors

        r = self.inspection
        scan = self.items[self.inspection_items[0]]
        rng = float(self.range.value)
        if r.ok:
            scan.heat = (deviation_colors(r.deviations[scan.display_idx], r.tolerance, rng) * 255).astype(np.uint8)
            scan.geom.colors = scan.heat
            self.colorbar.image = _colorbar(r.tolerance, rng)
            self.colorbar.visible = True
            self.hist.figure = _histogram(r.deviations, r.tolerance, rng)
            self.hist.visible = True
        s = r.stats
        head = f"### {'PASS' if r.verdict == 'pass' else 'FAIL' if r.verdict == 'fail' else 'FAILED'}"
        body = [head, r.reason]
        if s is not None and r.ok:
            body.append(
                f"n {s.n:,} · mean {s.mean:+.4g} · std {s.std:.4g} · RMS {s.rms:.4g}  \n"
                f"min {s.min:+.4g} · max {s.max:+.4g} · p05 {s.p05:+.4g} · p95 {s.p95:+.4g}  \n"
                f"within {s.within_tolerance_pct:.2f}% · above {s.above_pct:.2f}% · below {s.below_pct:.2f}%"
            )
            body.append(f"fit: {r.fit.inlier_fraction * 100:.1f}% inliers, RMS {r.fit.rms:.4g}" if r.fit else "")
        self.verdict.content = "\n\n".join(b for b in body if b)

    def _place_callout(self, event) -> None:
        from registration.geometry import pick_point
        from registration.transforms import apply

        with self.lock:
            if self.inspection is None or not self.inspection.ok:
                self.notify("No inspection", "run an inspection, then click the heatmap to place a callout")
                return
            scan = self.items[self.inspection_items[0]]
            cad = self.items[self.inspection_items[1]]
            W = scan.world_points()
            o = np.asarray(event.ray_origin) + self.world_origin
            diag = float(np.linalg.norm(np.ptp(W, axis=0)))
            k = pick_point(W, o, event.ray_direction, radius=max(0.006 * diag, 2.0 * self.inspection.scan_spacing))
            if k is None:
                self.notify("No point there", "click on the scan's heatmap")
                return
            dev = float(self.inspection.deviations[k])
            p_cad = self.inspection.points_cad[k]
            self.callouts.append({"point": [float(v) for v in p_cad], "deviation": dev, "note": f"callout {len(self.callouts) + 1}",
                                  "index": int(k)})
            world = apply(cad.T, p_cad[None])[0] - self.world_origin
            self.callout_nodes.append(self.client.scene.add_label(
                f"/callouts/{len(self.callout_nodes)}", f"#{len(self.callouts)} {dev:+.4g}", position=world))
            self.callout_nodes.append(self.client.scene.add_icosphere(
                f"/callouts/dot{len(self.callout_nodes)}", radius=0.004 * diag, color=(20, 20, 20), position=world))
            self.callout_info.content = "**Callouts**  \n" + "  \n".join(
                f"#{i + 1}: ({', '.join(f'{v:.4g}' for v in c['point'])}) {c['deviation']:+.4g}" for i, c in enumerate(self.callouts))

    # ------------------------------------------------------------------ export
    def write_reports(self) -> dict:
        from registration import ParameterError

        from .report import write_all

        with self.lock:
            if self.inspection is None:
                raise ParameterError("run an inspection first")
            scan = self.items[self.inspection_items[0]]
            cad = self.items[self.inspection_items[1]]
            out = self.dir / f"report-{uuid.uuid4().hex[:6]}"
            callouts = [{k: c[k] for k in ("point", "deviation", "note")} for c in self.callouts]
            return write_all(self.inspection, out, scan_path=scan.name, cad_path=cad.name, cad_mesh=cad.mesh,
                             callouts=callouts, color_range=float(self.range.value))

    def _download(self, key: str) -> None:
        def work():
            summ = self.write_reports()
            path = Path(summ["files"][key])
            self.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
            self.notify("Download", f"{path.name} ({path.stat().st_size / 1024:.0f} kB)")

        self.run_job("export", work)


def _spacing_hint(points: np.ndarray) -> float:
    from registration.preprocess import measure_spacing

    try:
        return float(measure_spacing(points, sample=2000))
    except Exception:  # noqa: BLE001 - a hint only
        return float(np.linalg.norm(np.ptp(points, axis=0))) / 500.0


def _colorbar(tol, rng: float) -> np.ndarray:
    """A horizontal colour bar image (RGB uint8) with the band marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report.figures import colormap

    lo, hi = -abs(rng), abs(rng)
    fig, ax = plt.subplots(figsize=(4.0, 0.7), dpi=100)
    grad = np.linspace(lo, hi, 512)[None, :]
    ax.imshow(grad, aspect="auto", cmap=colormap(tol, lo, hi), extent=(lo, hi, 0, 1), vmin=lo, vmax=hi)
    for v in (tol.lower, tol.upper):
        if lo < v < hi:
            ax.axvline(v, color="k", lw=1.2)
    ax.set_yticks([])
    ax.tick_params(labelsize=7)
    fig.tight_layout(pad=0.2)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))


def _histogram(dev: np.ndarray, tol, rng: float):
    import plotly.graph_objects as go

    lo, hi = -abs(rng), abs(rng)
    d = np.clip(dev, lo, hi)
    counts, edges = np.histogram(d, bins=80, range=(lo, hi))
    centers = 0.5 * (edges[1:] + edges[:-1])
    color = ["#2b8a3e" if tol.lower <= c <= tol.upper else ("#c92a2a" if c > tol.upper else "#1c7ed6") for c in centers]
    fig = go.Figure(go.Bar(x=centers, y=counts, marker_color=color, width=(hi - lo) / 80))
    for v in (tol.lower, tol.upper):
        fig.add_vline(x=v, line_dash="dash", line_color="black")
    fig.update_layout(margin=dict(l=10, r=10, t=24, b=10), title=dict(text="deviation histogram", font=dict(size=12)),
                      showlegend=False, bargap=0, height=260)
    return fig
