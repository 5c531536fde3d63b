"""One browser tab: its state (:mod:`.state`), its scene (:mod:`.scene`), one worker thread for its long
jobs with a progress bar, and its panels, each owning its controls: Inspect (:mod:`.inspect_panel`), Align and
Stitch (:mod:`.align_panel`), Files (:mod:`.files_panel`), Production (:mod:`.production`), Export
(:mod:`.export_panel`), and the level of detail (:mod:`.lod`).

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
from scanqc.app.ui.align_panel import AlignPanel, StitchPanel
from scanqc.app.ui.compare_panel import ComparePanel
from scanqc.app.ui.export_panel import ExportPanel
from scanqc.app.ui.files_panel import FilesPanel
from scanqc.app.ui.handles import CLICK_ACTIONS, build_top
from scanqc.app.ui.inspect_controls import build_legend
from scanqc.app.ui.inspect_panel import InspectPanel
from scanqc.app.ui.lod import LevelOfDetail
from scanqc.app.ui.production import ProductionPanel
from scanqc.app.ui.state import Item, WorkspaceState, safe_filename

log = logging.getLogger(__name__)


DEMO_PART = {"cad": "cad/featuretype.STL", "scan": "scans/featuretype_scan.ply", "units": "inch", "tolerance": 0.004}
GDT_PART = {
    "cad": "cad/nist_pmi/nist_ctc_01_asme1_ap242.stp",
    "scan": "scans/nist_ctc_01_scan.ply",
    "units": "mm",
    "tolerance": 0.1,
}


class Workspace:
    """One browser tab's work: the shared state and scene, its jobs and notifications; the panels do the rest."""

    def __init__(self, app, client) -> None:
        self.app, self.client = app, client
        self.lock = threading.RLock()
        self.state = WorkspaceState(display_points=app.display_points)
        self.views: dict[str, scene.ItemView] = {}
        self.job: threading.Thread | None = None
        self.pending: list = []  # files that arrived while a job ran: (label, work), run in turn
        self.dir = app.work_dir / f"tab-{client.client_id}-{uuid.uuid4().hex[:8]}"
        self.dir.mkdir(parents=True, exist_ok=True)
        gui = client.gui
        self.top = build_top(gui)
        legend = build_legend(gui)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Inspect"):
            self.inspect = InspectPanel(self, legend)
        with tabs.add_tab("Align"):
            self.align = AlignPanel(self)
        with tabs.add_tab("Stitch"):
            self.stitch = StitchPanel(self)
        with tabs.add_tab("Compare"):
            self.compare = ComparePanel(self, legend)
        with tabs.add_tab("Files"):
            self.files = FilesPanel(self)
        with tabs.add_tab("Production"):
            self.production = ProductionPanel(self, self.inspect)
        with tabs.add_tab("Export"):
            self.export = ExportPanel(self, self.inspect)
        self.click_mode = gui.add_dropdown("Click action", options=CLICK_ACTIONS, initial_value="callout")
        self.lod = LevelOfDetail(self)
        client.scene.on_click()(self._on_click)
        self._refuse_large_uploads_early()
        self.upload_key = self._offer_http_uploads()

    def color_range(self) -> float:
        """The deviation colour map's half range (the Inspect tab's)."""
        return float(self.inspect.h.range.value)

    def _on_click(self, event) -> None:
        mode = self.click_mode.value
        if mode == "none" or self.state.world_origin is None:
            return
        self.guard(lambda: (self.inspect.callouts.place if mode == "callout" else self.align.pick_pair)(event))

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
        self.top.progress.visible = True
        self.top.progress.value = 100.0 * received / size
        self.top.activity.content = (
            f"*uploading* {safe_filename(name)} ({100 * received / size:.0f}% of {size / 2**20:.1f} MB)"
        )

    def upload_done(self, path: Path, name: str) -> None:
        self.guard(lambda: self.files.ingest(path, safe_filename(name)))

    def upload_refused(self, name: str, reason: str) -> None:
        self.top.progress.visible = False
        self.notify("Upload refused", reason, error=True)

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
    def guard(self, fn) -> None:
        """Run a UI action: expected errors become a notification, nothing propagates."""
        from scanqc.app.requests import RequestError
        from scanqc.app.words import PROBLEM_WORDS
        from scanqc.registration import ScanQCError

        try:
            fn()
        except (ScanQCError, RequestError) as exc:
            words = PROBLEM_WORDS.get(getattr(exc, "code", ""))  # the inspector's words by its code, figures after
            self.notify("Cannot do that", f"{words} ({exc})" if words else str(exc), error=True)
        except Exception as exc:
            log.exception("UI action failed")
            self.notify("Unexpected error", f"{type(exc).__name__}: {exc}", error=True)

    def notify(self, title: str, body: str, *, error: bool = False):
        """An action's outcome: a notification that dismisses itself (errors stay longer), and the
        activity line; returns the notification (a panel removes one that is no longer true). The status
        line above stays the current verdict."""
        self.top.activity.content = f"*{title}*: {body}"
        return self.client.add_notification(
            title, body, auto_close_seconds=20.0 if error else 6.0, color="red" if error else None
        )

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
        "odometry": "following the sensor",
        "loops": "closing loops",
        "rgbd": "reconstructing the RGB-D sequence",
        "compare": "comparing",
        "normals": "estimating normals",
        "distances": "measuring the distances",
        "regions": "grouping the change",
        "read": "reading",
    }

    def say(self, stage: str, fraction: float, message: str) -> None:
        """Progress from the library (any thread): the bar, and the stage in plain words (the library's
        own message goes to the log)."""
        self.top.progress.visible = True
        self.top.progress.value = float(np.clip(100.0 * fraction, 0, 100))
        self.top.activity.content = f"*{self.STAGES.get(stage, stage)}* ({100 * fraction:.0f}%)"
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
                    self.guard(work)
                finally:
                    self.top.progress.value = 100.0
                    self.top.progress.visible = False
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
            self.files.item_gui(item)
            self.refresh_selectors()
            if item.kind == "scan":  # the scan just loaded is the one to inspect next (the next part of a line)
                self.inspect.h.scan_sel.value = item.name
        return item

    def redraw(self, item: Item) -> None:
        scene.draw_geom(self.client.scene, item, self.views[item.id])
        self.refresh_detail(item)

    def refresh_detail(self, item: Item) -> None:
        """Its level of detail again (new colours), where one is drawn."""
        if self.views[item.id].detail is not None:
            self.lod.refine(item, again=True)

    def undo_preview(self, item: Item, status: str) -> None:
        """The scan as the state has it (its colours, its pose) and the status line as it was: what an
        inspection that failed half-way had drawn early goes."""
        with self.lock:
            self.redraw(item)
            self.show_pose(item)
        self.top.status.content = status

    def show_pose(self, item: Item) -> None:
        scene.place(self.views[item.id], self.state.display_T(item))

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
                self.inspect.cleared()
            self.refresh_selectors()

    def refresh_selectors(self) -> None:
        self.inspect.items_changed(self.state)
        self.align.items_changed(self.state)
        self.stitch.items_changed(self.state)
        self.compare.items_changed(self.state)

    def load_demo(self) -> None:
        """The bundled samples: the featuretype part's scan and CAD (inspected at once), and two bunny
        scans to stitch (hidden until asked for)."""
        from scanqc.app.paths import sample

        def bunnies():
            for nm in ("bun000.ply", "bun045.ply"):
                bunny = self.files.load_file(str(sample(f"bunny/{nm}")))
                self.files.set_visible(bunny, False)
                self.files.set_stitch(bunny, True)  # the demo's pieces to stitch (the part's scan is not one)

        self.run_job("demo", lambda: self._inspect_sample(DEMO_PART, then=bunnies))

    def load_gdt_sample(self) -> None:
        """One click: the NIST CTC-01 part with its PMI and ScanQC's simulated scan of it, inspected (the
        feature, GD&T and size tables; the datums in the view)."""
        self.run_job("sample", lambda: self._inspect_sample(GDT_PART))

    def _inspect_sample(self, part: dict, then=None) -> None:
        from scanqc.app.paths import sample

        files, h = self.files, self.inspect.h
        cad = files.load_file(str(sample(part["cad"])))
        scan = files.load_file(str(sample(part["scan"])))
        if then is not None:
            then()
        scan.units = cad.units = part["units"]
        h.scan_sel.value, h.cad_sel.value = scan.name, cad.name
        h.scan_units.value = h.cad_units.value = part["units"]
        h.tol.value, h.range.value = part["tolerance"], 2 * part["tolerance"]
        self.inspect.inspect_now()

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
