"""Callouts on the inspected scan: a click on the heatmap places one (picked against the full-resolution
scan on the server), each drawn as a numbered label and a dot, listed in the Inspect tab, and the feature
under it drawn over the map. The callouts themselves live in the tab's state (they go into the report)."""

from __future__ import annotations

import numpy as np

from scanqc.app.ui import actions, gdt_view, scene
from scanqc.registration.transforms import apply


class Callouts:
    """The Inspect tab's callouts in the view: their nodes, and the selected feature's points."""

    def __init__(self, ws, h) -> None:
        self.ws, self.h = ws, h  # h: the Inspect tab's handles (callout_info)
        self.nodes: list = []
        self.selected_nodes: list = []

    def clear_nodes(self) -> None:
        for nd in self.nodes:
            nd.remove()
        self.nodes = []
        self.h.callout_info.content = ""

    def clear(self) -> None:
        with self.ws.lock:
            self.ws.state.clear_callouts()
            self.clear_nodes()

    def remove(self, number: int) -> None:
        with self.ws.lock:
            self.ws.state.remove_callout(number)
            self.draw()

    def draw(self) -> None:
        """Every callout as a label and a dot (by its own number); a label near another callout's or a region's is
        lifted clear of it."""
        self.clear_nodes()
        st, sc = self.ws.state, self.ws.client.scene
        if st.inspection is None or not st.callouts:
            return
        scan, cad = st.inspected()
        diag = float(np.linalg.norm(np.ptp(scan.world_points(), axis=0)))
        unit = scene.unit_of(st.inspection)
        placed = [np.asarray(nd.position) for nd in self.ws.inspect.region_nodes]  # never over a region's label
        for k, c in enumerate(st.callouts):
            world = apply(cad.T, np.asarray(c.point)[None])[0] - st.world_origin
            lift = sum(1 for q in placed if np.linalg.norm(q - world) < 0.04 * diag)  # stack labels that would overlap
            placed.append(world)
            label_at = world + np.array([0.0, 0.0, 0.025 * diag * lift])
            self.nodes.append(
                sc.add_label(f"/callouts/l{k}", f"#{c.number} {c.deviation:+.4g} {unit}", position=label_at)
            )
            self.nodes.append(
                sc.add_icosphere(f"/callouts/d{k}", radius=0.004 * diag, color=(20, 20, 20), position=world)
            )
        self.h.callout_info.content = f"**Callouts** ({unit})  \n" + "  \n".join(
            f"#{x.number}: ({', '.join(f'{v:.4g}' for v in x.point)}) {x.deviation:+.4g} {x.on}".rstrip()
            for x in st.callouts
        )

    def place(self, event) -> None:
        ws = self.ws
        with ws.lock:
            st = ws.state
            if st.inspection is None or not st.inspection.ok:
                ws.notify("No inspection", "run an inspection, then click the heatmap to place a callout")
                return
            c = actions.place_callout(st, event.ray_origin, event.ray_direction)
            if c is None:
                ws.notify("No point there", "click on the scan's heatmap")
                return
            self.draw()
            self.select_feature(gdt_view.feature_of(st.inspection, c.index))

    def select_feature(self, f) -> None:
        """The clicked feature's edge drawn over the heatmap (magenta), replacing the last one; inside it the
        map's colours stay in view."""
        for nd in self.selected_nodes:
            nd.remove()
        self.selected_nodes = []
        if f is None:
            return
        st, client = self.ws.state, self.ws.client
        scan, _ = st.inspected()
        edge = gdt_view.rim(st.inspection.points_cad, f.points)
        idx = edge[:: max(1, len(edge) // 30000)]
        world = apply(scan.T, scan.points[idx]) - st.world_origin
        toward = np.asarray(client.camera.position) - world  # drawn a little nearer the camera than the heatmap
        world = world + scan.point_size * toward / np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-300)
        self.selected_nodes.append(
            client.scene.add_point_cloud(
                "/selected", world.astype(np.float32), colors=(230, 0, 200), point_size=1.6 * scan.point_size
            )
        )
