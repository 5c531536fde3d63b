"""The Inspect tab: its controls, the run and the instant re-judge, and what an inspection shows (the heatmap
and its legend, statistics, GD&T tables, worst regions, datums, sections). Each button builds the request and
calls :mod:`.actions`; the panel only shows the outcome. Callouts are :mod:`.callouts`'."""

from __future__ import annotations

import io
import logging
import time

import numpy as np

from scanqc.app.requests import InspectRequest, RequestError, build
from scanqc.app.ui import actions, gdt_view, scene
from scanqc.app.ui.callouts import Callouts
from scanqc.app.ui.handles import refresh_dropdown
from scanqc.app.ui.inspect_controls import build_inspect
from scanqc.app.words import VERDICT_WORDS, plain_words
from scanqc.registration.transforms import apply, translation

log = logging.getLogger(__name__)


class InspectPanel:
    """The Inspect tab of one workspace: its controls (``h``), the nodes it drew in the view, and the run."""

    def __init__(self, ws, legend: dict) -> None:
        self.ws = ws
        self.h = build_inspect(ws.client.gui, legend)
        self.region_nodes: list = []
        self.region_buttons: list = []
        self.datum_nodes: list = []
        self.section_nodes: list = []
        self._verdict_note = None  # the notification of the last run's verdict, while it is still up
        self.part = ""  # the identity (Part / serial) of the part whose inspection is shown
        self.callouts = Callouts(ws, self.h)
        self._wire()

    def _wire(self) -> None:
        h, g, ws = self.h, self.ws.guard, self.ws
        h.run_inspection.on_click(lambda e: g(lambda: ws.run_job("inspect", self.inspect_now)))
        h.tol.on_update(lambda e: g(self._rejudge))
        h.pass_pct.on_update(lambda e: g(self._rejudge))
        h.excursion.on_update(lambda e: g(self._rejudge))
        h.excursion_size.on_update(lambda e: g(self._rejudge))
        h.rule.on_update(lambda e: g(self._rejudge))
        h.standard.on_update(
            lambda e: g(
                lambda: setattr(
                    ws.top.activity, "content", f"*Sizes by {h.standard.value}*: measured so at the next Run inspection"
                )
            )
        )
        h.range.on_update(lambda e: g(self._recolor))
        h.clear_callouts.on_click(lambda e: g(self.callouts.clear))
        h.add_section.on_click(lambda e: g(lambda: ws.run_job("section", self._add_section)))
        h.remove_callout.on_click(lambda e: g(lambda: self.callouts.remove(int(h.callout_number.value))))
        h.details_box.on_update(lambda e: g(lambda: setattr(h.details, "visible", bool(h.details_box.value))))
        h.scan_sel.on_update(lambda e: g(self._scan_changed))
        h.cad_sel.on_update(lambda e: g(lambda: (self._units_of(h.cad_sel, h.cad_units), self._say_band_unit())))
        h.cad_units.on_update(lambda e: g(self._say_band_unit))

    def items_changed(self, state) -> None:
        refresh_dropdown(self.h.scan_sel, state.names("cloud"))
        refresh_dropdown(self.h.cad_sel, state.names("mesh"))

    def request(self) -> InspectRequest:
        """The panel's values as the inspection request (the CLI's and the API's model)."""
        h = self.h
        units = {
            k: (None if v == "auto" else v)
            for k, v in (("scan_units", h.scan_units.value), ("cad_units", h.cad_units.value))
        }
        fields = {k: (t.value.strip() or None) for k, t in h.report_fields.items()}
        return build(
            InspectRequest,
            tolerance=float(h.tol.value),
            pass_pct=float(h.pass_pct.value),
            max_excursion=float(h.excursion.value) or None,
            excursion_size=(float(h.excursion_size.value) or None) if float(h.excursion.value) else None,
            decision_rule=h.rule.value,
            standard=h.standard.value,
            range=float(h.range.value),
            flexible=bool(h.flexible.value),
            **units,
            **fields,
        )

    def _say_band_unit(self) -> None:
        """The tolerance's number is in the CAD's unit: said beside it, so a new part's unit is never missed."""
        h, st = self.h, self.ws.state
        unit = h.cad_units.value
        if unit == "auto" and h.cad_sel.value in st.names():
            unit = getattr(st.by_name(h.cad_sel.value).mesh, "units", None) or "auto"
        h.band_unit.content = (
            f"Tolerance and colour range in **{unit}** (the CAD's unit)"
            if unit != "auto"
            else "Tolerance and colour range in the CAD's unit (choose *CAD units* to say which)"
        )

    def _shown(self) -> bool:
        """Whether the Scan and CAD chosen are the ones whose inspection is shown (else a value typed is for the
        next run, and re-judges nothing)."""
        st, h = self.ws.state, self.h
        if st.inspection is None:
            return False
        scan, cad = st.inspected()
        return (h.scan_sel.value, h.cad_sel.value) == (scan.name, cad.name)

    def _scan_changed(self) -> None:
        """Another scan is another part: its units follow it, and the last part's serial does not carry over."""
        self._units_of(self.h.scan_sel, self.h.scan_units)
        self.h.report_fields["part"].value = ""

    def _units_of(self, selector, units) -> None:
        """The units shown follow the item chosen (the ones last used with it, else auto)."""
        if selector.value in self.ws.state.names():
            units.value = self.ws.state.by_name(selector.value).units

    def inspect_now(self) -> None:
        ws, st, h = self.ws, self.ws.state, self.h
        scan, cad = st.by_name(h.scan_sel.value), st.by_name(h.cad_sel.value)
        req = self.request()
        scan.units, cad.units = h.scan_units.value, h.cad_units.value
        t0 = time.perf_counter()
        with ws.lock:
            old = st.inspection_items

        def preview(T, measure) -> None:  # the points shown, measured and drawn on the CAD before the rest
            D = translation(-st.world_origin) @ cad.T @ T @ translation(scan.origin)
            dev = measure(scan.display_idx)
            scene.preview_heat(ws.views[scan.id], D, dev, req.tolerance_band(), float(h.range.value))
            ws.top.status.content = f"*map drawn, the verdict follows*: {scan.name} against {cad.name}"

        before = ws.top.status.content
        try:
            r = actions.inspect_items(st, scan, cad, req, on_progress=ws.say, on_preview=preview)
        except Exception:
            ws.undo_preview(scan, before)  # an early map must not outlive a run that did not finish
            raise
        log.info("inspection of %d points: %.2f s", len(scan.points), time.perf_counter() - t0)
        self.present(r, scan, cad, old, part=req.part or "")

    def present(self, r, scan, cad, old, *, part: str = "", title: str = "Inspection") -> None:
        """A new inspection (``state.inspection``) on screen: the previous map goes, the scan on the CAD, the
        panel, the top line naming the part, the view framed and the verdict said once."""
        ws, st = self.ws, self.ws.state
        with ws.lock:
            if old and old[0] in st.items:
                ws.redraw(st.items[old[0]])  # the previous heatmap goes
            self.part = part
            self.callouts.clear_nodes()
            ws.show_pose(scan)
            self.show()
        ws.frame_view([scan, cad])
        words = plain_words(r.problems) if not r.ok else r.reason
        if self._verdict_note is not None:
            self._verdict_note.remove()
        self._verdict_note = ws.notify(f"{title}: {VERDICT_WORDS[r.verdict]}", words, error=not r.ok)

    def _rejudge(self) -> None:
        with self.ws.lock:
            if self.ws.state.inspection is None:
                return
            if not self._shown():
                scan, cad = self.ws.state.inspected()
                self.ws.top.activity.content = (
                    f"*Not re-judged*: the values are for the next *Run inspection* (the page shows {scan.name} "
                    f"against {cad.name})"
                )
                return
            try:
                req = self.request()
            except RequestError:
                return  # a half-typed number: judge again once it is valid
            self.ws.state.rejudge(
                req.tolerance_band(), req.pass_pct, (req.max_excursion, req.excursion_size), req.decision_rule
            )
            self.show()
            self._verdict_now()

    def _verdict_now(self) -> None:
        """After a re-judge nothing on the page may state the old verdict or band: the inspection's notification
        goes, and the activity line says the new verdict."""
        r = self.ws.state.inspection
        if self._verdict_note is not None:
            self._verdict_note.remove()
            self._verdict_note = None
        if r.ok:
            self.ws.top.activity.content = f"*Re-judged: {VERDICT_WORDS[r.verdict]}*: {r.reason}"

    def _recolor(self) -> None:
        with self.ws.lock:
            if self.ws.state.inspection is not None:
                self.show()

    def show(self) -> None:
        """The current inspection everywhere the panel and the view show it."""
        from scanqc.app.report.figures import colorbar_image

        ws, h = self.ws, self.h
        r = ws.state.inspection
        scan, cad = ws.state.inspected()
        rng = float(h.range.value)
        if r.ok:
            from scanqc.app.report.figures import color_range

            shown = color_range(r.tolerance, rng)[1]
            if abs(shown - rng) > 1e-9 * max(shown, 1e-300):  # the box says the range drawn, never another
                rng = h.range.value = shown
            scan.heat = scene.heat_colors(r, scan, rng)
            ws.views[scan.id].geom.colors = scan.heat
            ws.refresh_detail(scan)
            h.colorbar.image = h.legend_bar.image = colorbar_image(r.tolerance, rng, unit=scene.unit_of(r))
            h.legend_bar.label = "deviation"  # (the Compare tab's map shares the legend)
            h.legend_text.content = scene.legend_text(r, scan.name, rng)
            h.hist.figure = scene.histogram(r.deviations, r.tolerance, rng, unit=scene.unit_of(r))
        h.colorbar.visible = h.hist.visible = h.legend.visible = r.ok  # a failed run shows no numbers
        h.verdict.content = scene.verdict_text(r)
        h.details.content = scene.details_text(r)
        ws.top.status.content = scene.status_line(r, scan.name, cad.name, self.part)
        h.gdt.content = gdt_view.gdt_html(r, scene.unit_of(r))
        h.features.content = gdt_view.features_markdown(r, scene.unit_of(r))
        self._show_regions(r, cad)
        self._show_datums(r, cad)
        if not r.sections:  # a new inspection: the previous one's sections go
            self._clear_sections()

    def cleared(self) -> None:
        """The inspected scan or CAD is gone: nothing of its inspection stays on screen."""
        self.callouts.clear_nodes()
        for nd in self.region_nodes + self.region_buttons + self.datum_nodes:
            nd.remove()
        self.region_nodes, self.region_buttons, self.datum_nodes = [], [], []
        self.h.colorbar.visible = self.h.hist.visible = self.h.legend.visible = False
        self.h.verdict.content = self.h.details.content = self.h.gdt.content = self.h.features.content = ""
        self.callouts.select_feature(None)
        self._clear_sections()
        self.ws.top.status.content = scene.status_line(None, "", "")

    def _clear_sections(self) -> None:
        for nd in self.section_nodes:
            nd.remove()
        self.section_nodes = []
        self.h.section_info.content = ""
        self.h.section_image.visible = False

    def _show_datums(self, r, cad) -> None:
        """The datum letters on their features and the failing features, labelled in the view."""
        ws = self.ws
        for nd in self.datum_nodes:
            nd.remove()
        self.datum_nodes = [
            ws.client.scene.add_label(f"/datums/{k}", text, position=apply(cad.T, p[None])[0] - ws.state.world_origin)
            for k, (text, p) in enumerate(gdt_view.datum_anchors(r))
        ]

    def _show_regions(self, r, cad) -> None:
        """The worst regions: a labelled marker in the view and a button that flies there."""
        ws = self.ws
        for nd in self.region_nodes + self.region_buttons:
            nd.remove()
        self.region_nodes, self.region_buttons = [], []
        if not r.ok:
            return
        unit = scene.unit_of(r)
        with self.h.regions_folder:
            if not r.regions:
                self.region_buttons.append(ws.client.gui.add_markdown("No out-of-tolerance region."))
        for k, g in enumerate(r.regions):
            world = apply(cad.T, np.asarray(g.center)[None])[0] - ws.state.world_origin
            label = scene.region_label(k, g, unit)
            self.region_nodes.append(ws.client.scene.add_label(f"/regions/{k}", label, position=world))
            with self.h.regions_folder:
                b = ws.client.gui.add_button(f"{label}, size {max(g.size):.3g} {unit}, {g.n_points} pts")
            size = max(g.size)
            b.on_click(lambda e, w=world, sz=size: ws.guard(lambda: self.fly_to(w, sz)))
            self.region_buttons.append(b)

    def fly_to(self, point, size: float) -> None:
        """Move the camera to look at ``point`` (display frame) from where it looks now, close enough to see it."""
        client, st = self.ws.client, self.ws.state
        cam = client.camera
        d = np.asarray(cam.position) - np.asarray(cam.look_at)
        d = d / (np.linalg.norm(d) or 1.0)
        dist = max(6.0 * size, 0.05 * float(np.linalg.norm(np.ptp(st.inspected()[1].points, axis=0))))
        with client.atomic():
            cam.position = np.asarray(point) + d * dist
            cam.look_at = point

    def _add_section(self) -> None:
        """A section of the current inspection: its figure in the panel, its outline in the view."""
        from PIL import Image

        from scanqc.app.report.figures import figure_png
        from scanqc.app.report.sections import section_figure

        ws, h = self.ws, self.h
        with ws.lock:
            c = actions.add_section(ws.state, str(h.section_text.value))
            r, (_, cad) = ws.state.inspection, ws.state.inspected()
            unit = scene.unit_of(r)
            png = figure_png(section_figure(c, r.tolerance, unit=unit, rng=float(h.range.value)))
            h.section_image.image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
            h.section_image.visible = True
            d = c.to_dict()
            h.section_info.content = (
                f"**Section {c.plane.name}**: {d['n_points']:,} points"
                + (f", deviation {d['min']:+.4g} .. {d['max']:+.4g} {unit}" if d["n_points"] else f": {d['note']}")
                + f" ({len(r.sections)} in the report)"
            )
            ws.notify("Section", f"{c.plane.name}: {d['n_points']:,} scan points in the cut")
            seg = c.plane.point + c.nominal_uv[..., :1] * c.u_axis + c.nominal_uv[..., 1:] * c.v_axis
            if len(seg):
                world = apply(cad.T, seg.reshape(-1, 3)).reshape(-1, 2, 3) - ws.state.world_origin
                self.section_nodes.append(
                    ws.client.scene.add_line_segments(
                        f"/sections/{len(r.sections)}", world.astype(np.float32), colors=(20, 20, 20), line_width=4.0
                    )
                )
