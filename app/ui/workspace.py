"""One browser tab: its state (:mod:`.state`), its controls (:mod:`.handles`), its scene
(:mod:`.scene`) and the actions its buttons run (:mod:`.actions`), tied together.

viser runs callbacks on a thread pool, so the state is guarded by the workspace's lock and long
work runs on one worker thread per tab, reporting through the progress bar."""

from __future__ import annotations

import logging
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from scanqc.app.ui import scene
from scanqc.app.ui.handles import build_handles
from scanqc.app.ui.lod import LevelOfDetail, count_words
from scanqc.app.ui.panels import AlignPanel, InspectPanel
from scanqc.app.ui.production import ProductionPanel
from scanqc.app.ui.state import Item, WorkspaceState, safe_filename

log = logging.getLogger(__name__)


class Workspace(InspectPanel, AlignPanel, ProductionPanel, LevelOfDetail):
    """One browser tab's work: items, undo history, the current inspection and its callouts."""

    def __init__(self, app, client) -> None:
        from scanqc.registration.inspection.deviation import Tolerance

        self.app, self.client = app, client
        self.lock = threading.RLock()
        self.state = WorkspaceState(display_points=app.display_points)
        self.views: dict[str, scene.ItemView] = {}
        self.job: threading.Thread | None = None
        self.pending: list = []  # files that arrived while a job ran: (label, work), run in turn
        self.callout_nodes: list = []
        self.pair_nodes: list = []
        self.gizmo = None
        self.dir = app.work_dir / f"tab-{client.client_id}-{uuid.uuid4().hex[:8]}"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.h = build_handles(
            client.gui,
            max_upload_bytes=app.max_upload_bytes,
            empty_histogram=scene.histogram(np.zeros(1), Tolerance.symmetric(0.1), 0.2),
        )
        self._wire()
        client.scene.on_click()(self._on_click)
        self._refuse_large_uploads_early()
        self.upload_key = self._offer_http_uploads()

    def _offer_http_uploads(self) -> str | None:
        """Register with the server's upload inbox and give this tab's page its key (see scanqc.app.ui.page):
        a file picked in the page then comes over HTTP in chunks, not over the websocket."""
        if self.app.uploads is None:
            return None
        inbox, api_port = self.app.uploads
        key = inbox.register(self)
        self.client.gui.add_html(f'<span data-scanqc-upload="{key}" data-api-port="{int(api_port)}"></span>')
        return key

    def close(self) -> None:
        """The tab is gone: its upload key with it (an unfinished upload's file is removed)."""
        if self.upload_key is not None:
            self.app.uploads[0].unregister(self.upload_key)

    # ------------------------------------------------------------------ uploads over HTTP
    # (scanqc.app.uploads.UploadSink)
    def upload_path(self, name: str) -> Path:
        return self.dir / f"{uuid.uuid4().hex[:8]}-{safe_filename(name)}"

    def upload_progress(self, name: str, received: int, size: int) -> None:
        self.h.progress.visible = True
        self.h.progress.value = 100.0 * received / size
        self.h.activity.content = (
            f"*uploading* {safe_filename(name)} ({100 * received / size:.0f}% of {size / 2**20:.1f} MB)"
        )

    def upload_done(self, path: Path, name: str) -> None:
        self._guard(lambda: self._ingest(path, safe_filename(name)))

    def upload_refused(self, name: str, reason: str) -> None:
        self.h.progress.visible = False
        self.notify("Upload refused", reason, error=True)

    def _wire(self) -> None:
        h, g = self.h, self._guard
        h.upload.on_upload(lambda e: g(self._on_upload))
        h.open_path.on_click(lambda e: g(self._open_path))
        h.frame_all.on_click(lambda e: g(self.frame_view))
        for name, button in h.views.items():
            button.on_click(lambda e, v=name: g(lambda: self.frame_view(view=v)))
        self._wire_inspect()
        self._wire_align()
        self._wire_production()
        self._wire_lod()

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
                self.notify(
                    "Upload refused",
                    f"{message.filename} is {size / 2**20:.0f} MB; the limit is "
                    f"{self.app.max_upload_bytes / 2**20:.0f} MB",
                    error=True,
                )

        iface.register_handler(_messages.FileTransferStartUpload, on_start)

    # ------------------------------------------------------------------ running things
    def _guard(self, fn) -> None:
        """Run a UI action: expected errors become a notification, nothing propagates."""
        from scanqc.app.requests import RequestError
        from scanqc.registration import ScanQCError

        try:
            fn()
        except (ScanQCError, RequestError) as exc:
            self.notify("Cannot do that", str(exc), error=True)
        except Exception as exc:
            log.exception("UI action failed")
            self.notify("Unexpected error", f"{type(exc).__name__}: {exc}", error=True)

    def notify(self, title: str, body: str, *, error: bool = False) -> None:
        """An action's outcome: a notification that dismisses itself (errors stay longer), and the
        activity line. The status line above stays the current verdict."""
        self.client.add_notification(
            title, body, auto_close_seconds=20.0 if error else 6.0, color="red" if error else None
        )
        self.h.activity.content = f"*{title}*: {body}"

    STAGES = {
        "prepare": "checking the CAD",
        "preprocess": "preparing",
        "global": "finding the part's pose",
        "icp": "refining the pose",
        "align": "aligning",
        "fit": "fitting to the CAD surface",
        "deviation": "measuring every point",
        "pairs": "matching scans",
        "features": "describing the scans",
        "optimize": "making the scans consistent",
        "multiview": "refining all scans",
        "fusion": "building the surface",
        "load": "reading",
        "report": "writing the report",
        "gdt": "measuring the features and the GD&T",
        "section": "cutting the section",
        "odometry": "following the camera",
        "loops": "closing loops",
        "rgbd": "reconstructing the RGB-D sequence",
    }

    def say(self, stage: str, fraction: float, message: str) -> None:
        """Progress from the library (any thread): the bar, and the stage in plain words (the library's
        own message goes to the log)."""
        self.h.progress.visible = True
        self.h.progress.value = float(np.clip(100.0 * fraction, 0, 100))
        self.h.activity.content = f"*{self.STAGES.get(stage, stage)}* ({100 * fraction:.0f}%)"
        log.debug("%s: %s", stage, message)

    def run_job(self, label: str, work, *, queue: bool = False) -> None:
        """Run ``work()`` off the event loop, one job per tab at a time; with ``queue`` (a file that
        arrived) it waits for the running job instead of being refused."""
        with self.lock:
            if self.job is not None and self.job.is_alive():
                if queue:
                    self.pending.append((label, work))
                    self.notify("Queued", "it runs when the tab's current job ends")
                else:
                    self.notify("Busy", "another job of this tab is still running")
                return

            def target():
                t0 = time.perf_counter()
                self.say(label, 0.0, "starting")
                try:
                    self.app.wait_warm()  # not beside the warm-up's own inspection
                    self._guard(work)
                finally:
                    self.h.progress.value = 100.0
                    self.h.progress.visible = False
                    log.info("%s took %.2f s", label, time.perf_counter() - t0)
                    threading.Thread(target=self._next_pending, daemon=True).start()

            self.job = threading.Thread(target=target, name=f"scanqc-{label}", daemon=True)
            self.job.start()

    def _next_pending(self) -> None:
        if self.job is not None:
            self.job.join()
        with self.lock:
            nxt = self.pending.pop(0) if self.pending else None
        if nxt is not None:
            self.run_job(*nxt, queue=True)

    # ------------------------------------------------------------------ items
    def add_geometry(self, geom, *, name: str, path: str = "", kind: str | None = None, T=None) -> Item:
        with self.lock:
            item = self.state.add(geom, name=name, path=path, kind=kind, T=T)
            self.views[item.id] = scene.draw(self.client.scene, item, self.state.display_T(item))
            self._item_gui(item)
            self._refresh_selectors()
            if item.cloud is not None:  # the scan just loaded is the one to inspect next (the next part of a line)
                self.h.scan_sel.value = item.name
        return item

    def redraw(self, item: Item) -> None:
        scene.draw_geom(self.client.scene, item, self.views[item.id])
        self.refresh_detail(item)

    def refresh_detail(self, item: Item) -> None:
        """Its level of detail again (new colours), where one is drawn."""
        if self.views[item.id].detail is not None:
            self.refine(item, again=True)

    def undo_preview(self, item: Item, status: str) -> None:
        """The scan as the state has it (its colours, its pose) and the status line as it was: what an
        inspection that failed half-way had drawn early goes."""
        with self.lock:
            self.redraw(item)
            self.show_pose(item)
        self.h.status.content = status

    def show_pose(self, item: Item) -> None:
        scene.place(self.views[item.id], self.state.display_T(item))

    def _item_gui(self, item: Item) -> None:
        g = self.client.gui
        with self.h.items_folder:
            folder = g.add_folder(f"{item.name} [{item.kind}]")
        with folder:
            self.views[item.id].count = g.add_markdown(count_words(item))
            vis = g.add_checkbox("Visible", initial_value=True)
            col = g.add_rgb("Colour", initial_value=item.color)
            handles = [vis, col]
            if item.cloud is not None:
                tick = g.add_checkbox("Include in stitch", initial_value=item.stitch)
                tick.on_update(lambda e: setattr(item, "stitch", bool(tick.value)))
                handles.append(tick)
            if item.cloud is not None:
                base = item.point_size / 1.5  # the point spacing
                size = g.add_slider("Point size (x spacing)", min=0.2, max=6.0, step=0.1, initial_value=1.5)
                across = g.add_markdown(self._size_words(item))
                size.on_update(lambda e: self._guard(lambda: self._set_size(item, size.value * base, across)))
                handles += [size, across]
            rm = g.add_button("Remove", color="red")
        vis.on_update(lambda e: self._guard(lambda: self.set_visible(item, vis.value)))
        col.on_update(lambda e: self._guard(lambda: self._set_color(item, col.value)))
        rm.on_click(lambda e: self._guard(lambda: self.remove(item.id)))
        self.views[item.id].gui = [folder, *handles, rm]

    def set_visible(self, item: Item, v: bool) -> None:
        item.visible = bool(v)
        self.views[item.id].geom.visible = item.visible
        if self.views[item.id].detail is not None:
            self.views[item.id].detail.visible = item.visible
        self.views[item.id].gui[1].value = item.visible

    def _set_color(self, item: Item, rgb) -> None:
        item.color = tuple(int(c) for c in rgb)
        if item.heat is None:
            self.redraw(item)

    def _set_size(self, item: Item, size: float, words=None) -> None:
        item.point_size = float(size)
        self.views[item.id].geom.point_size = item.point_size
        if self.views[item.id].detail is not None:
            self.views[item.id].detail.point_size = item.point_size
        if words is not None:
            words.content = self._size_words(item)

    @staticmethod
    def _size_words(item: Item) -> str:
        """The point size in the file's own length (its unit when chosen, else 'file units')."""
        unit = item.units if item.units not in ("", "auto") else "file units"
        return f"points drawn {item.point_size:.3g} {unit} across"

    def remove(self, item_id: str) -> None:
        with self.lock:
            was_inspected = bool(self.state.inspection_items and item_id in self.state.inspection_items)
            item = self.state.remove(item_id)
            if item is None:
                return
            view = self.views.pop(item_id)
            if view.detail is not None:
                view.detail.remove()
            view.node.remove()
            view.gui[0].remove()
            if was_inspected:
                self._show_cleared()
            self._refresh_selectors()

    def _refresh_selectors(self) -> None:
        names, h = self.state.names(), self.h
        for dd, opts in (
            (h.moving, names),
            (h.fixed, names),
            (h.scan_sel, self.state.names("cloud")),
            (h.cad_sel, self.state.names("mesh")),
        ):
            opts = opts or ["-"]
            cur = dd.value
            dd.options = opts
            if cur in opts:
                dd.value = cur
        if len(names) >= 2 and h.moving.value == h.fixed.value:
            h.moving.value, h.fixed.value = names[-1], names[0]

    # ------------------------------------------------------------------ loading
    def load_file(self, path: str, *, name: str | None = None) -> Item:
        from scanqc.registration import load

        want = name or Path(path).name
        item = self.add_geometry(load(path), name=want, path=str(path))
        if item.name != want:
            self.notify("Loaded again", f"{want} is already loaded: this copy is {item.name}")
        return item

    def _on_upload(self) -> None:
        f = self.h.upload.value
        if not f.name:
            return
        size, limit = len(f.content), self.app.max_upload_bytes
        if size > limit:
            self.notify(
                "Upload refused", f"{f.name} is {size / 2**20:.0f} MB; the limit is {limit / 2**20:.0f} MB", error=True
            )
            return
        dest = self.upload_path(f.name)
        dest.write_bytes(f.content)
        self._ingest(dest, safe_filename(f.name))

    def _ingest(self, dest: Path, name: str) -> None:
        """An uploaded file (either way) into the scene; a .zip is an RGB-D sequence to reconstruct."""
        if name.lower().endswith(".zip"):  # a zip of an RGB-D sequence's folder
            self.run_job("rgbd", lambda: self._rgbd(dest, name), queue=True)
            return
        self.run_job("load", lambda: self._loaded(self.load_file(str(dest), name=name)), queue=True)

    def _open_path(self) -> None:
        path = self.h.path_text.value.strip()
        if not path:
            self.notify("No path", "type a file path on the server first", error=True)
            return
        allowed = self.app.allowed(path)  # refused the same way whether or not the file exists
        if allowed.is_dir() or allowed.suffix.lower() == ".zip":  # an RGB-D sequence (a folder or its zip)
            self.run_job("rgbd", lambda: self._rgbd(allowed, allowed.name))
            return
        self.run_job("load", lambda: self._loaded(self.load_file(str(allowed), name=Path(path).name)))

    def _rgbd(self, path: Path, name: str) -> None:
        """An RGB-D sequence (``scanqc rgbd``'s job) to its coloured mesh in the scene and a summary."""
        from scanqc.app.archive import extract_zip
        from scanqc.app.requests import RgbdRequest
        from scanqc.app.tasks import rgbd_folder

        tag = uuid.uuid4().hex[:8]
        folder = (
            path
            if path.is_dir()
            else extract_zip(path, self.dir / f"{tag}-seq", max_bytes=4 * self.app.max_upload_bytes)
        )
        result, summ = rgbd_folder(RgbdRequest(), folder, self.dir / f"{tag}-rgbd", on_progress=self.say)
        if result.mesh is not None:
            self.add_geometry(result.mesh, name=f"{Path(name).stem}-fused", kind="mesh")
            self.frame_view()
        left = "; ".join(f"frame {k} left out: {why}" for k, why in result.left_out.items())
        self.notify(
            "RGB-D " + ("reconstructed" if result.ok else "failed"),
            summ["reason"] + (f" ({left})" if left else ""),
            error=not result.ok,
        )

    def _loaded(self, item: Item) -> None:
        self.notify("Loaded", f"{item.name}: {len(item.points):,} {'vertices' if item.mesh is not None else 'points'}")
        self.frame_view()

    def load_demo(self) -> None:
        """The bundled samples: the featuretype part's scan and CAD (inspected at once), and two bunny
        scans to stitch (hidden until asked for)."""
        from scanqc.app.paths import sample

        def work():
            cad = self.load_file(str(sample("cad/featuretype.STL")))
            scan = self.load_file(str(sample("scans/featuretype_scan.ply")))
            for nm in ("bun000.ply", "bun045.ply"):
                self.set_visible(self.load_file(str(sample(f"bunny/{nm}"))), False)
            self.views[scan.id].gui[3].value = scan.stitch = False  # the part's scan is for inspection, not stitching
            h = self.h
            scan.units = cad.units = "inch"  # the featuretype part is drawn in inches (the selectors show them)
            h.scan_sel.value, h.cad_sel.value = scan.name, cad.name
            h.scan_units.value = h.cad_units.value = "inch"
            h.tol.value, h.range.value = 0.004, 0.008
            self._inspect_now()

        self.run_job("demo", work)

    def frame_view(self, items: list[Item] | None = None, *, view: str = "isometric") -> None:
        items = items or [it for it in self.state.items.values() if it.visible]
        if not items or self.state.world_origin is None:
            return
        P = np.vstack([it.world_points()[:: max(1, len(it.points) // 5000)] for it in items]) - self.state.world_origin
        position, look_at = scene.camera_for(P, view)
        cam = self.client.camera
        with self.client.atomic():  # position first: viser moves look_at along with a new position
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = position
            cam.look_at = look_at
            reach = float(np.linalg.norm(np.asarray(position) - look_at)) + float(np.linalg.norm(np.ptp(P, axis=0)))
            cam.near, cam.far = 1e-3 * reach, 20.0 * reach  # a metre-sized part in mm is not cut by the default planes
