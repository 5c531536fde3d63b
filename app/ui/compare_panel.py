"""The Compare tab: two loaded items compared without a CAD (C2C, C2M or M3C2 with its level of detection), in
the view's world frame. The result is drawn as its own point cloud coloured by distance ("Only significant":
the rest grey), the legend says the level of detection, the regions of significant change are labelled in
the view and listed (a button flies there). The request is the CLI's and the API's (CompareRequest)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.app.requests import CompareRequest, build
from scanqc.app.ui.handles import refresh_dropdown
from scanqc.registration import ParameterError

GREY = np.array([170, 170, 170], np.uint8)
NUMBERS = (
    ("projection_scale", "Projection scale"),
    ("normal_scale", "Normal scale(s)"),
    ("max_depth", "Max depth"),
    ("registration_error", "Registration error"),
    ("threshold", "Threshold (C2C/C2M)"),
)


@dataclass
class CompareHandles:
    reference: object
    compared: object
    method: object
    align: object
    orientation: object
    numbers: dict  # field -> text input (blank: from the data)
    run: object
    only_significant: object
    info: object
    regions_folder: object


def build_compare(gui) -> CompareHandles:
    fields = CompareRequest.model_fields
    h = dict(
        reference=gui.add_dropdown("Reference", options=["-"], initial_value="-"),
        compared=gui.add_dropdown("Compared", options=["-"], initial_value="-"),
        method=gui.add_dropdown("Method", options=["m3c2", "c2c", "c2m"], initial_value="m3c2"),
        align=gui.add_dropdown("Align first", options=["none", "best-fit", "stable"], initial_value="none"),
        orientation=gui.add_dropdown(
            "Normals", options=["outward", "up", "+x", "-x", "+y", "-y", "+z", "-z"], initial_value="outward"
        ),
    )
    gui.add_markdown("Blank numbers are chosen from the data (point spacing, roughness) and said with the result.")
    numbers = {k: gui.add_text(label, initial_value="", hint=fields[k].description) for k, label in NUMBERS}
    h.update(
        numbers=numbers,
        run=gui.add_button("Run comparison"),
        only_significant=gui.add_checkbox("Only significant", initial_value=False),
        info=gui.add_markdown(""),
        regions_folder=gui.add_folder("Regions of change"),
    )
    return CompareHandles(**h)


def _floats(name: str, text: str):
    parts = [t for t in text.replace(",", " ").split() if t]
    try:
        values = [float(t) for t in parts]
    except ValueError:
        raise ParameterError(f"{name}: '{text}' is not a number") from None
    return values if name == "normal_scale" else (values[0] if values else None)


class ComparePanel:
    """The Compare tab's controls, the drawn result and its labels."""

    def __init__(self, ws, legend: dict) -> None:
        self.ws, self.legend = ws, legend
        self.h = build_compare(ws.client.gui)
        self.result = None
        self.item = None  # the drawn result (an item of its own)
        self.nodes: list = []
        self.h.run.on_click(lambda e: ws.guard(self._run))
        self.h.only_significant.on_update(lambda e: ws.guard(self._recolor))

    def items_changed(self, state) -> None:
        names = [n for n in state.names() if self.item is None or n != self.item.name]
        refresh_dropdown(self.h.reference, names)
        refresh_dropdown(self.h.compared, [n for n in state.names("cloud") if n in names])
        if len(names) >= 2 and self.h.reference.value == self.h.compared.value:
            self.h.reference.value = next(n for n in names if n != self.h.compared.value)

    def request(self) -> CompareRequest:
        h = self.h
        fields = {k: _floats(k, box.value) for k, box in h.numbers.items()}
        fields = {k: v for k, v in fields.items() if v not in (None, [])}
        return build(
            CompareRequest, method=h.method.value, align=h.align.value, orientation=h.orientation.value, **fields
        )

    def _run(self) -> None:
        ws = self.ws
        st = ws.state
        ref, cmp_ = st.by_name(self.h.reference.value), st.by_name(self.h.compared.value)
        if ref is cmp_:
            raise ParameterError("Reference and Compared must be different items")
        req = self.request()

        def work():
            from scanqc.registration import Mesh, PointCloud
            from scanqc.registration.inspection.compare import compare

            with ws.lock:
                R = Mesh(ref.world_points(), ref.mesh.faces, ref.name) if ref.mesh is not None else None
                R = R if R is not None else PointCloud(ref.world_points(), name=ref.name)
                C = cmp_.world_points()
            r = compare(R, C, config=req.to_config(), seed=req.seed, on_progress=ws.say)
            with ws.lock:
                self.show(r, ref.name, cmp_.name)
                if r.ok:  # the map alone in view: the epochs under it hidden (Files shows them again)
                    for it in (ref, cmp_):
                        ws.files.set_visible(it, False)
                    ws.frame_view([self.item])
            ws.notify("Comparison " + r.status, r.reason, error=not r.ok)

        ws.run_job("compare", work)

    def show(self, r, ref_name: str, cmp_name: str) -> None:
        """The result everywhere the tab and the view show it (the previous one's drawing goes)."""
        from scanqc.app.ui import compare_view

        ws = self.ws
        self.result = r
        self._clear()
        self.h.info.content = compare_view.summary_markdown(r, ref_name, cmp_name) + (
            "\n\nThe two epochs are hidden under the map: *Files* shows them again." if r.ok else ""
        )
        self.legend["legend"].visible = r.ok
        if not r.ok:
            return
        from scanqc.registration import PointCloud

        self.item = ws.add_geometry(
            PointCloud(r.points, name="comparison"), name=f"{r.method}: {cmp_name}", kind="comparison"
        )
        self._recolor()
        self.legend["legend_bar"].image = compare_view.colorbar(r)
        self.legend["legend_bar"].label = f"{r.method.upper()} distance"
        self.legend["legend_text"].content = compare_view.legend_markdown(r)
        self._regions(r)

    def _recolor(self) -> None:
        from scanqc.app.report.compare import distance_colors

        r, item = self.result, self.item
        if r is None or item is None or item.id not in self.ws.state.items:
            return
        rgb = distance_colors(r)
        if self.h.only_significant.value:
            sig = r.significant if r.significant is not None else np.zeros(len(rgb), bool)
            rgb[~sig] = GREY
        item.heat = rgb[item.display_idx]
        self.ws.redraw(item)

    def _regions(self, r) -> None:
        ws = self.ws
        with self.h.regions_folder:
            if not r.regions:
                self.nodes.append(ws.client.gui.add_markdown("No region of significant change."))
        for k, g in enumerate(r.regions[:20]):
            world = np.asarray(g.center) - ws.state.world_origin
            label = f"{g.label}: {g.max:+.3g}"
            self.nodes.append(ws.client.scene.add_label(f"/compare/{k}", label, position=world))
            with self.h.regions_folder:
                b = ws.client.gui.add_button(f"{label}, mean {g.mean:+.3g}, area {g.area:.3g}, {g.n_points} pts")
            size = float(max(g.size)) or 1.0
            b.on_click(lambda e, w=world, sz=size: ws.guard(lambda: ws.inspect.fly_to(w, sz)))
            self.nodes.append(b)

    def _clear(self) -> None:
        for nd in self.nodes:
            nd.remove()
        self.nodes = []
        if self.item is not None and self.item.id in self.ws.state.items:
            self.ws.remove(self.item.id)
        self.item = None
