"""The Export tab: the current inspection's reports and files (with its callouts), and the fused mesh."""

from __future__ import annotations

import uuid
from pathlib import Path

from scanqc.app.ui import actions
from scanqc.registration import ParameterError, save_mesh

EXPORTS = (
    ("Download report.html", "html"),
    ("Download report.pdf", "pdf"),
    ("Download deviations.csv", "csv"),
    ("Download deviation.ply", "ply"),
)


class ExportPanel:
    """The Export tab of one workspace; the reports are written from the Inspect tab's request."""

    def __init__(self, ws, inspect) -> None:
        self.ws, self.inspect = ws, inspect
        gui = ws.client.gui
        gui.add_markdown("Reports of the current inspection (with its callouts).")
        self.downloads = {key: gui.add_button(label) for label, key in EXPORTS}
        self.download_mesh = gui.add_button("Download the fused mesh (PLY)")
        for key, button in self.downloads.items():
            button.on_click(lambda e, k=key: ws.guard(lambda: self._download(k)))
        self.download_mesh.on_click(lambda e: ws.guard(self._download_mesh))

    def write_reports(self) -> dict:
        ws = self.ws
        with ws.lock:
            return actions.write_reports(ws.state, ws.dir / f"report-{uuid.uuid4().hex[:6]}", self.inspect.request())

    def _download(self, key: str) -> None:
        ws = self.ws

        def work():
            files = self.write_reports()["files"]
            if key not in files:
                raise ParameterError("NOT INSPECTED: there are no deviations to export; the report says why")
            path = Path(files[key])
            ws.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
            ws.notify("Download", f"{path.name} ({path.stat().st_size / 1024:.0f} kB)")

        ws.run_job("export", work)

    def _download_mesh(self) -> None:
        ws = self.ws
        meshes = [it for it in ws.state.items.values() if it.kind == "mesh"]
        if not meshes:
            raise ParameterError("no fused mesh yet: stitch with TSDF or Poisson fusion first")
        it = meshes[-1]
        path = ws.dir / f"{it.name}.ply"
        save_mesh(path, it.mesh)
        ws.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
