"""The Files tab: uploads from the browser and paths on the server (under the data roots) into the tab's
items, an RGB-D folder or zip reconstructed, and each item's own controls (visible, colour, point size,
include in stitch, remove); the standard views."""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from pathlib import Path

from scanqc.app.ui.lod import count_words
from scanqc.app.ui.state import Item, safe_filename

VIEWS = ("isometric", "top", "front", "right")


def loadable(folder: Path) -> list[str]:
    """The names of the files in ``folder`` the Files tab can open (scans, meshes, CAD, RGB-D zips), sorted."""
    from scanqc.registration.io import MESH_FORMATS, POINT_FORMATS

    exts = {*POINT_FORMATS, *MESH_FORMATS, ".zip"}
    return sorted((p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in exts), key=str.lower)


def is_rgbd_folder(folder: Path) -> bool:
    """A folder laid out as an RGB-D sequence (TUM's rgb.txt and depth.txt, or Redwood's depth/ images)."""
    return (folder / "depth").is_dir() or ((folder / "rgb.txt").is_file() and (folder / "depth.txt").is_file())


@dataclass
class FilesHandles:
    upload: object
    path_text: object
    open_path: object
    folder_files: object  # the files of a folder opened by path, to pick one (hidden until then)
    gdt_sample: object  # one click: the NIST part with PMI and its simulated scan, inspected
    frame_all: object
    views: dict
    items_folder: object


def build_files(gui, max_upload_bytes: int) -> FilesHandles:
    h = dict(
        upload=gui.add_upload_button(
            "Upload scan or CAD",
            hint=f"up to {max_upload_bytes // 2**20} MB; a .zip of an RGB-D folder is reconstructed",
        ),
        path_text=gui.add_text("Path on server", initial_value=""),
        open_path=gui.add_button("Open path"),
        folder_files=gui.add_dropdown("File in folder", options=["-"], initial_value="-", visible=False),
        gdt_sample=gui.add_button("Open the GD&T sample (NIST CTC-01)"),
        frame_all=gui.add_button("Frame all"),
    )
    h["views"] = {name: gui.add_button(f"View: {name}") for name in VIEWS}
    h["items_folder"] = gui.add_folder("Loaded items")
    return FilesHandles(**h)


class FilesPanel:
    """The Files tab of one workspace: loading, and every item's controls."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self._folder: Path | None = None  # the folder whose files the picker lists
        self.h = h = build_files(ws.client.gui, ws.app.max_upload_bytes)
        g = ws.guard
        h.upload.on_upload(lambda e: g(self._on_upload))
        h.open_path.on_click(lambda e: g(self._open_path))
        h.folder_files.on_update(lambda e: g(self._open_listed))
        h.gdt_sample.on_click(lambda e: g(ws.load_gdt_sample))
        h.frame_all.on_click(lambda e: g(ws.frame_view))
        for name, button in h.views.items():
            button.on_click(lambda e, v=name: g(lambda: ws.frame_view(view=v)))

    # ------------------------------------------------------------------ an item's controls
    def item_gui(self, item: Item) -> None:
        ws, g = self.ws, self.ws.client.gui
        with self.h.items_folder:
            folder = g.add_folder(f"{item.name} [{item.kind}]")
        with folder:
            ws.views[item.id].count = g.add_markdown(count_words(item))
            vis = g.add_checkbox("Visible", initial_value=True)
            col = g.add_rgb("Colour", initial_value=item.color)
            handles = [vis, col]
            if item.cloud is not None:
                tick = g.add_checkbox("Include in stitch", initial_value=item.stitch)
                tick.on_update(lambda e: ws.guard(lambda: self.set_stitch(item, bool(tick.value))))
                base = item.point_size / 1.5  # the point spacing
                size = g.add_slider("Point size (x spacing)", min=0.2, max=6.0, step=0.1, initial_value=1.5)
                across = g.add_markdown(self._size_words(item))
                size.on_update(lambda e: ws.guard(lambda: self._set_size(item, size.value * base, across)))
                handles += [tick, size, across]
            rm = g.add_button("Remove", color="red")
        vis.on_update(lambda e: ws.guard(lambda: self.set_visible(item, vis.value)))
        col.on_update(lambda e: ws.guard(lambda: self._set_color(item, col.value)))
        rm.on_click(lambda e: ws.guard(lambda: ws.remove(item.id)))
        ws.views[item.id].gui = [folder, *handles, rm]

    def set_visible(self, item: Item, v: bool) -> None:
        view = self.ws.views[item.id]
        item.visible = bool(v)
        view.geom.visible = item.visible
        if view.detail is not None:
            view.detail.visible = item.visible
        view.gui[1].value = item.visible

    def set_stitch(self, item: Item, v: bool) -> None:
        item.stitch = bool(v)
        if self.ws.views[item.id].gui[3].value != item.stitch:
            self.ws.views[item.id].gui[3].value = item.stitch
        self.ws.stitch.items_changed(self.ws.state)

    def _set_color(self, item: Item, rgb) -> None:
        item.color = tuple(int(c) for c in rgb)
        if item.heat is None:
            self.ws.redraw(item)

    def _set_size(self, item: Item, size: float, words=None) -> None:
        view = self.ws.views[item.id]
        item.point_size = float(size)
        view.geom.point_size = item.point_size
        if view.detail is not None:
            view.detail.point_size = item.point_size
        if words is not None:
            words.content = self._size_words(item)

    @staticmethod
    def _size_words(item: Item) -> str:
        """The point size in the file's own length: its unit when chosen or declared, else said to be unstated."""
        declared = getattr(item.mesh, "units", None) if item.mesh is not None else None
        unit = item.units if item.units not in ("", "auto") else declared
        if unit:
            return f"points drawn {item.point_size:.3g} {unit} across"
        return f"points drawn {item.point_size:.3g} across (the file's own unit: not stated; choose it in Inspect)"

    # ------------------------------------------------------------------ loading
    def load_file(self, path: str, *, name: str | None = None) -> Item:
        from scanqc.registration import load

        want = name or Path(path).name
        item = self.ws.add_geometry(load(path), name=want, path=str(path))
        if item.name != want:
            self.ws.notify("Loaded again", f"{want} is already loaded: this copy is {item.name}")
        return item

    def _on_upload(self) -> None:
        f = self.h.upload.value
        if not f.name:
            return
        size, limit = len(f.content), self.ws.app.max_upload_bytes
        if size > limit:
            self.ws.notify(
                "Upload refused", f"{f.name} is {size / 2**20:.0f} MB; the limit is {limit / 2**20:.0f} MB", error=True
            )
            return
        dest = self.ws.upload_path(f.name)
        dest.write_bytes(f.content)
        self.ingest(dest, safe_filename(f.name))

    def ingest(self, dest: Path, name: str) -> None:
        """An uploaded file (either way) into the scene; a .zip is an RGB-D sequence to reconstruct."""
        if name.lower().endswith(".zip"):  # a zip of LiDAR frames, or of an RGB-D sequence's folder
            from scanqc.app.ui.sequence_view import is_lidar, open_sequence

            if is_lidar(dest):
                self.ws.run_job("odometry", lambda: open_sequence(self.ws, dest, name), queue=True)
                return
            self.ws.run_job("rgbd", lambda: self._rgbd(dest, name), queue=True)
            return
        self.ws.run_job("load", lambda: self._loaded(self.load_file(str(dest), name=name)), queue=True)

    def _open_path(self) -> None:
        ws = self.ws
        path = self.h.path_text.value.strip()
        if not path:
            ws.notify("No path", "type a file path on the server first", error=True)
            return
        allowed = ws.app.allowed(path)  # refused the same way whether or not the file exists
        from scanqc.app.ui.sequence_view import is_lidar, open_sequence

        if (allowed.is_dir() or allowed.suffix.lower() == ".zip") and allowed.exists() and is_lidar(allowed):
            ws.run_job("odometry", lambda: open_sequence(ws, allowed, allowed.name))
            return
        if allowed.is_dir() and not is_rgbd_folder(allowed):
            self._list_folder(allowed)
            return
        if allowed.is_dir() or allowed.suffix.lower() == ".zip":  # an RGB-D sequence (a folder or its zip)
            ws.run_job("rgbd", lambda: self._rgbd(allowed, allowed.name))
            return
        ws.run_job("load", lambda: self._loaded(self.load_file(str(allowed), name=Path(path).name)))

    def _list_folder(self, folder: Path) -> None:
        """A plain folder: its loadable files to pick from (the pick opens it), or why there are none."""
        names = loadable(folder)
        h = self.h
        self._folder = folder
        if not names:
            h.folder_files.visible = False
            self.ws.notify("Nothing to open", f"{folder.name}/ holds no scan, mesh, CAD or RGB-D zip", error=True)
            return
        h.folder_files.options = ["-", *names]
        h.folder_files.value = "-"
        h.folder_files.visible = True
        self.ws.notify("Folder", f"{folder.name}/: {len(names)} file(s); pick one under *File in folder*")

    def _open_listed(self) -> None:
        name = self.h.folder_files.value
        if name == "-" or self._folder is None:
            return
        self.h.path_text.value = str(self._folder / name)
        self.h.folder_files.value = "-"
        self._open_path()

    def _rgbd(self, path: Path, name: str) -> None:
        """An RGB-D sequence (``scanqc rgbd``'s job) to its coloured mesh in the scene and a summary."""
        from scanqc.app.archive import extract_zip
        from scanqc.app.requests import RgbdRequest
        from scanqc.app.tasks import rgbd_folder

        ws = self.ws
        tag = uuid.uuid4().hex[:8]
        folder = (
            path if path.is_dir() else extract_zip(path, ws.dir / f"{tag}-seq", max_bytes=4 * ws.app.max_upload_bytes)
        )
        result, summ = rgbd_folder(RgbdRequest(), folder, ws.dir / f"{tag}-rgbd", on_progress=ws.say)
        if result.mesh is not None:
            ws.add_geometry(result.mesh, name=f"{Path(name).stem}-fused", kind="mesh")
            ws.frame_view()
        left = "; ".join(f"frame {k} left out: {why}" for k, why in result.left_out.items())
        ws.notify(
            "RGB-D " + ("reconstructed" if result.ok else "failed"),
            summ["reason"] + (f" ({left})" if left else ""),
            error=not result.ok,
        )

    def _loaded(self, item: Item) -> None:
        kind = "vertices" if item.mesh is not None else "points"
        self.ws.notify("Loaded", f"{item.name}: {len(item.points):,} {kind}")
        self.ws.frame_view()
