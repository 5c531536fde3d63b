"""The tab's panels as the workspace's behaviour: Inspect (run, instant re-judge, heatmap, callouts,
export) and Align + Stitch (auto / ICP, gizmo, picked pairs, undo, stitch). Each button builds its
request and calls :mod:`.actions`; these methods only show the outcome."""

from __future__ import annotations

import logging
import time
import uuid
from pathlib import Path

import numpy as np

from scanqc.app.requests import AlignRequest, StitchRequest, build
from scanqc.app.ui import actions, gdt_view, scene
from scanqc.app.words import VERDICT_WORDS, plain_words

log = logging.getLogger(__name__)


class InspectPanel:
    def _wire_inspect(self) -> None:
        h, g = self.h, self._guard
        h.run_inspection.on_click(lambda e: g(lambda: self.run_job("inspect", self._inspect_now)))
        h.tol.on_update(lambda e: g(self._rejudge))
        h.pass_pct.on_update(lambda e: g(self._rejudge))
        h.range.on_update(lambda e: g(self._recolor))
        for key, button in h.downloads.items():
            button.on_click(lambda e, k=key: g(lambda: self._download(k)))
        h.download_mesh.on_click(lambda e: g(self._download_mesh))
        h.clear_callouts.on_click(lambda e: g(self._clear_callouts))
        h.add_section.on_click(lambda e: g(lambda: self.run_job("section", self._add_section)))
        h.remove_callout.on_click(lambda e: g(lambda: self._remove_callout(int(h.callout_number.value))))
        h.details_box.on_update(lambda e: g(lambda: setattr(h.details, "visible", bool(h.details_box.value))))
        h.scan_sel.on_update(lambda e: g(lambda: self._units_of(h.scan_sel, h.scan_units)))
        h.cad_sel.on_update(lambda e: g(lambda: self._units_of(h.cad_sel, h.cad_units)))
        self.region_nodes, self.region_buttons, self.datum_nodes, self.section_nodes, self.selected_nodes = (
            [],
            [],
            [],
            [],
            [],
        )

    def inspect_request(self):
        """The panel's values as the inspection request (the CLI's and the API's model)."""
        from scanqc.app.requests import InspectRequest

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
            range=float(h.range.value),
            flexible=bool(h.flexible.value),
            **units,
            **fields,
        )

    def _units_of(self, selector, units) -> None:
        """The units shown follow the item chosen (the ones last used with it, else auto)."""
        if selector.value in self.state.names():
            units.value = self.state.by_name(selector.value).units

    def _inspect_now(self) -> None:
        st = self.state
        scan, cad = st.by_name(self.h.scan_sel.value), st.by_name(self.h.cad_sel.value)
        req = self.inspect_request()
        scan.units, cad.units = self.h.scan_units.value, self.h.cad_units.value
        t0 = time.perf_counter()
        with self.lock:
            old = st.inspection_items

        def preview(T, measure) -> None:  # the points shown, measured and drawn on the CAD before the rest
            from scanqc.registration.transforms import translation

            D = translation(-st.world_origin) @ cad.T @ T @ translation(scan.origin)
            dev = measure(scan.display_idx)
            scene.preview_heat(self.views[scan.id], D, dev, req.tolerance_band(), float(self.h.range.value))
            self.h.status.content = f"*map drawn, the verdict follows*: {scan.name} against {cad.name}"

        before = self.h.status.content
        try:
            r = actions.inspect_items(st, scan, cad, req, on_progress=self.say, on_preview=preview)
        except Exception:
            self.undo_preview(scan, before)  # an early map must not outlive a run that did not finish
            raise
        with self.lock:
            if old and old[0] in st.items:
                self.redraw(st.items[old[0]])  # the previous heatmap goes
            self._clear_callout_nodes()
            self.show_pose(scan)
            self._show_inspection()
        self.last_inspection_s = time.perf_counter() - t0
        log.info("inspection of %d points: %.2f s", len(scan.points), self.last_inspection_s)
        self.frame_view([scan, cad])
        self.notify(
            f"Inspection: {VERDICT_WORDS[r.verdict]}",
            plain_words(r.problems) if not r.ok else r.reason,
            error=not r.ok,
        )

    def _rejudge(self) -> None:
        from scanqc.app.requests import RequestError

        with self.lock:
            if self.state.inspection is None:
                return
            try:
                req = self.inspect_request()
            except RequestError:
                return  # a half-typed number: judge again once it is valid
            self.state.rejudge(req.tolerance_band(), req.pass_pct)
            self._show_inspection()

    def _recolor(self) -> None:
        with self.lock:
            if self.state.inspection is not None:
                self._show_inspection()

    def _show_inspection(self) -> None:
        from scanqc.app.report.figures import colorbar_image

        r, h = self.state.inspection, self.h
        scan, cad = self.state.inspected()
        rng = float(h.range.value)
        if r.ok:
            scan.heat = scene.heat_colors(r, scan, rng)
            self.views[scan.id].geom.colors = scan.heat
            self.refresh_detail(scan)
            h.colorbar.image = h.legend_bar.image = colorbar_image(r.tolerance, rng, unit=scene.unit_of(r))
            h.legend_text.content = scene.legend_text(r, scan.name, rng)
            h.hist.figure = scene.histogram(r.deviations, r.tolerance, rng, unit=scene.unit_of(r))
        h.colorbar.visible = h.hist.visible = h.legend.visible = (
            r.ok
        )  # a failed run shows no numbers (nor the last part's)
        h.verdict.content = scene.verdict_text(r)
        h.details.content = scene.details_text(r)
        h.status.content = scene.status_line(r, scan.name, cad.name)
        h.gdt.content = gdt_view.gdt_markdown(r, scene.unit_of(r))
        h.features.content = gdt_view.features_markdown(r, scene.unit_of(r))
        self._show_regions(r, cad)
        self._show_datums(r, cad)
        if not r.sections:  # a new inspection: the previous one's sections go
            self._clear_sections()

    def _clear_sections(self) -> None:
        for nd in self.section_nodes:
            nd.remove()
        self.section_nodes = []
        self.h.section_info.content = ""
        self.h.section_image.visible = False

    def _show_datums(self, r, cad) -> None:
        """The datum letters on their features and the failing features, labelled in the view."""
        from scanqc.registration.transforms import apply

        for nd in self.datum_nodes:
            nd.remove()
        self.datum_nodes = [
            self.client.scene.add_label(
                f"/datums/{k}", text, position=apply(cad.T, p[None])[0] - self.state.world_origin
            )
            for k, (text, p) in enumerate(gdt_view.datum_anchors(r))
        ]

    def _show_regions(self, r, cad) -> None:
        """The worst regions: a labelled marker in the view and a button that flies there."""
        from scanqc.registration.transforms import apply

        for nd in self.region_nodes + self.region_buttons:
            nd.remove()
        self.region_nodes, self.region_buttons = [], []
        if not r.ok:
            return
        unit = scene.unit_of(r)
        with self.h.regions_folder:
            if not r.regions:
                self.region_buttons.append(self.client.gui.add_markdown("No out-of-tolerance region."))
        for k, g in enumerate(r.regions):
            world = apply(cad.T, np.asarray(g.center)[None])[0] - self.state.world_origin
            self.region_nodes.append(
                self.client.scene.add_label(f"/regions/{k}", scene.region_label(k, g, unit), position=world)
            )
            with self.h.regions_folder:
                b = self.client.gui.add_button(
                    f"{scene.region_label(k, g, unit)}, size {max(g.size):.3g}, {g.n_points} pts"
                )
            size = max(g.size)
            b.on_click(lambda e, w=world, sz=size: self._guard(lambda: self.fly_to(w, sz)))
            self.region_buttons.append(b)

    def fly_to(self, point, size: float) -> None:
        """Move the camera to look at ``point`` (display frame) from where it looks now, close enough to see it."""
        cam = self.client.camera
        d = np.asarray(cam.position) - np.asarray(cam.look_at)
        d = d / (np.linalg.norm(d) or 1.0)
        dist = max(6.0 * size, 0.05 * float(np.linalg.norm(np.ptp(self.state.inspected()[1].points, axis=0))))
        with self.client.atomic():
            cam.position = np.asarray(point) + d * dist
            cam.look_at = point

    def _add_section(self) -> None:
        """A section of the current inspection: its figure in the panel, its outline in the view."""
        from scanqc.app.report.figures import figure_png
        from scanqc.app.report.sections import section_figure
        from scanqc.registration.transforms import apply

        with self.lock:
            c = actions.add_section(self.state, str(self.h.section_text.value))
            r, (_, cad) = self.state.inspection, self.state.inspected()
            unit = scene.unit_of(r)
            png = figure_png(section_figure(c, r.tolerance, unit=unit, rng=float(self.h.range.value)))
            import io

            from PIL import Image

            self.h.section_image.image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
            self.h.section_image.visible = True
            d = c.to_dict()
            self.h.section_info.content = (
                f"**Section {c.plane.name}**: {d['n_points']:,} points"
                + (f", deviation {d['min']:+.4g} .. {d['max']:+.4g} {unit}" if d["n_points"] else f": {d['note']}")
                + f" ({len(r.sections)} in the report)"
            )
            self.notify("Section", f"{c.plane.name}: {d['n_points']:,} scan points in the cut")
            seg = c.plane.point + c.nominal_uv[..., :1] * c.u_axis + c.nominal_uv[..., 1:] * c.v_axis
            if len(seg):
                world = apply(cad.T, seg.reshape(-1, 3)).reshape(-1, 2, 3) - self.state.world_origin
                self.section_nodes.append(
                    self.client.scene.add_line_segments(
                        f"/sections/{len(r.sections)}", world.astype(np.float32), colors=(20, 20, 20), line_width=2.0
                    )
                )

    def _clear_callout_nodes(self) -> None:
        for nd in self.callout_nodes:
            nd.remove()
        self.callout_nodes = []
        self.h.callout_info.content = ""

    def _show_cleared(self) -> None:
        self._clear_callout_nodes()
        for nd in self.region_nodes + self.region_buttons:
            nd.remove()
        self.region_nodes, self.region_buttons = [], []
        self.h.colorbar.visible = self.h.hist.visible = self.h.legend.visible = False
        for nd in self.datum_nodes:
            nd.remove()
        self.datum_nodes = []
        self.h.verdict.content = self.h.details.content = self.h.gdt.content = self.h.features.content = ""
        self._select_feature(None)
        self._clear_sections()
        self.h.status.content = scene.status_line(None, "", "")

    def _clear_callouts(self) -> None:
        with self.lock:
            self.state.clear_callouts()
            self._clear_callout_nodes()

    def _remove_callout(self, number: int) -> None:
        with self.lock:
            self.state.remove_callout(number)
            self._draw_callouts()

    def _draw_callouts(self) -> None:
        """Every callout as a label and a dot (numbered in order); labels of close callouts are lifted apart."""
        from scanqc.registration.transforms import apply

        self._clear_callout_nodes()
        st = self.state
        if st.inspection is None or not st.callouts:
            return
        scan, cad = st.inspected()
        diag = float(np.linalg.norm(np.ptp(scan.world_points(), axis=0)))
        unit, placed = scene.unit_of(st.inspection), []
        for k, c in enumerate(st.callouts):
            world = apply(cad.T, np.asarray(c.point)[None])[0] - st.world_origin
            lift = sum(1 for q in placed if np.linalg.norm(q - world) < 0.04 * diag)  # stack labels that would overlap
            placed.append(world)
            label_at = world + np.array([0.0, 0.0, 0.025 * diag * lift])
            self.callout_nodes.append(
                self.client.scene.add_label(f"/callouts/l{k}", f"#{k + 1} {c.deviation:+.4g} {unit}", position=label_at)
            )
            self.callout_nodes.append(
                self.client.scene.add_icosphere(
                    f"/callouts/d{k}", radius=0.004 * diag, color=(20, 20, 20), position=world
                )
            )
        self.h.callout_info.content = f"**Callouts** ({unit})  \n" + "  \n".join(
            f"#{i + 1}: ({', '.join(f'{v:.4g}' for v in x.point)}) {x.deviation:+.4g} {x.on}".rstrip()
            for i, x in enumerate(st.callouts)
        )

    def _place_callout(self, event) -> None:
        with self.lock:
            st = self.state
            if st.inspection is None or not st.inspection.ok:
                self.notify("No inspection", "run an inspection, then click the heatmap to place a callout")
                return
            c = actions.place_callout(st, event.ray_origin, event.ray_direction)
            if c is None:
                self.notify("No point there", "click on the scan's heatmap")
                return
            self._draw_callouts()
            self._select_feature(gdt_view.feature_of(st.inspection, c.index))

    def _select_feature(self, f) -> None:
        """The clicked feature's scan points drawn over the heatmap (magenta), replacing the last one."""
        from scanqc.registration.transforms import apply

        for nd in self.selected_nodes:
            nd.remove()
        self.selected_nodes = []
        if f is None:
            return
        scan, _ = self.state.inspected()
        idx = f.points[:: max(1, len(f.points) // 30000)]
        world = apply(scan.T, scan.points[idx]) - self.state.world_origin
        toward = np.asarray(self.client.camera.position) - world  # drawn a little nearer the camera than the heatmap
        world = world + scan.point_size * toward / np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-300)
        self.selected_nodes.append(
            self.client.scene.add_point_cloud(
                "/selected", world.astype(np.float32), colors=(230, 0, 200), point_size=1.6 * scan.point_size
            )
        )

    def write_reports(self) -> dict:
        with self.lock:
            return actions.write_reports(
                self.state, self.dir / f"report-{uuid.uuid4().hex[:6]}", self.inspect_request()
            )

    def _download(self, key: str) -> None:
        from scanqc.registration import ParameterError

        def work():
            files = self.write_reports()["files"]
            if key not in files:
                raise ParameterError("NOT INSPECTED: there are no deviations to export; the report says why")
            path = Path(files[key])
            self.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)
            self.notify("Download", f"{path.name} ({path.stat().st_size / 1024:.0f} kB)")

        self.run_job("export", work)

    def _download_mesh(self) -> None:
        from scanqc.registration import ParameterError, save_mesh

        meshes = [it for it in self.state.items.values() if it.kind == "mesh"]
        if not meshes:
            raise ParameterError("no fused mesh yet: stitch with TSDF or Poisson fusion first")
        it = meshes[-1]
        path = self.dir / f"{it.name}.ply"
        save_mesh(path, it.mesh)
        self.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)


class AlignPanel:
    def _wire_align(self) -> None:
        h, g = self.h, self._guard
        h.auto_align.on_click(lambda e: g(lambda: self._align(refine_only=False)))
        h.refine.on_click(lambda e: g(lambda: self._align(refine_only=True)))
        h.gizmo_box.on_update(lambda e: g(self._toggle_gizmo))
        h.align_pairs.on_click(lambda e: g(self._align_pairs))
        h.clear_pairs.on_click(lambda e: g(self._clear_pairs))
        h.undo.on_click(lambda e: g(self._undo))
        h.stitch.on_click(lambda e: g(self._stitch))

    def _pair_items(self):
        from scanqc.registration import ParameterError

        mv, fx = self.state.by_name(self.h.moving.value), self.state.by_name(self.h.fixed.value)
        if mv is fx:
            raise ParameterError("Moving and Fixed must be different items")
        return mv, fx

    def _undo(self) -> None:
        with self.lock:
            moved = self.state.undo()
            if not moved:
                self.notify("Nothing to undo", "no alignment step recorded")
                return
            for it in moved:
                self.show_pose(it)
            self.h.align_info.content = f"Undid one step ({len(moved)} item(s)); {len(self.state.history)} left."

    def _align(self, *, refine_only: bool) -> None:
        mv, fx = self._pair_items()

        def work():
            r = actions.align_items(
                self.state,
                mv,
                fx,
                refine_only=refine_only,
                on_progress=self.say,
                config=build(
                    AlignRequest, method=self.h.align_method.value, global_method=self.h.align_global.value
                ).to_config(),
            )
            lines = [
                f"**{r.status.upper()}** {mv.name} -> {fx.name}: {r.reason}",
                f"fitness {r.fitness:.3f}, inlier RMSE {r.inlier_rmse:.4g}, overlap {r.overlap:.3f}, "
                f"{r.timings['total_s']:.2f} s",
            ]
            if r.ok:
                with self.lock:
                    self.show_pose(mv)
            else:
                lines.append("Pose left unchanged: pre-align with the gizmo or picked pairs, then *Refine*.")
            self.h.align_info.content = "\n\n".join(lines)
            self.notify("Alignment " + r.status, r.reason, error=not r.ok)

        self.run_job("align", work)

    def _toggle_gizmo(self) -> None:
        from scanqc.registration.transforms import translation

        with self.lock:
            if self.gizmo is not None:
                self.gizmo.remove()
                self.gizmo = None
            if not self.h.gizmo_box.value:
                return
            item = self.state.by_name(self.h.moving.value)
            D = self.state.display_T(item)
            scale = 0.3 * float(np.linalg.norm(np.ptp(item.points, axis=0)))
            self.gizmo = self.client.scene.add_transform_controls(
                "/gizmo", scale=scale, wxyz=scene.wxyz(D[:3, :3]), position=D[:3, 3], depth_test=False
            )
            start: dict = {}

            @self.gizmo.on_update
            def _(event) -> None:
                with self.lock:
                    if event.phase == "start":
                        start["T"] = item.T.copy()
                    D2 = scene.matrix(event.target.wxyz, event.target.position)
                    self.state.move(
                        item, translation(self.state.world_origin) @ D2 @ translation(-item.origin), record=False
                    )
                    self.show_pose(item)
                    if event.phase == "end" and "T" in start:
                        self.state.push([(item.id, start.pop("T"))])

    def _on_click(self, event) -> None:
        mode = self.h.click_mode.value
        if mode == "none" or self.state.world_origin is None:
            return
        self._guard(lambda: (self._place_callout if mode == "callout" else self._pick_pair)(event))

    def _pick_pair(self, event) -> None:
        with self.lock:
            st = self.state
            mv, fx = self._pair_items()
            want_moving = st.wants_moving_pick()
            item = mv if want_moving else fx
            hit = actions.pick(item, st.world_origin, event.ray_origin, event.ray_direction)
            if hit is None:
                self.notify("No point there", f"click on {item.name}")
                return
            st.add_pick(hit[1])
            r = 0.01 * float(np.linalg.norm(np.ptp(item.points, axis=0)))
            self.pair_nodes.append(
                self.client.scene.add_icosphere(
                    f"/pairs/{len(self.pair_nodes)}",
                    radius=r,
                    color=(255, 60, 60) if want_moving else (60, 200, 60),
                    position=hit[1] - st.world_origin,
                )
            )
            self.h.align_info.content = (
                f"{len(st.complete_pairs())} pair(s) picked; next: click on **{(fx if want_moving else mv).name}**."
            )

    def _align_pairs(self) -> None:
        with self.lock:
            mv, _ = self._pair_items()
            n = len(self.state.complete_pairs())
            res = actions.align_from_pairs(self.state, mv)
            self.show_pose(mv)
            self._clear_pairs()
            self.h.align_info.content = (
                f"Aligned {mv.name} from {n} pairs: residual RMS {np.sqrt(np.mean(res**2)):.4g}, "
                f"max {res.max():.4g}. *Refine from current pose* to finish with ICP."
            )

    def _clear_pairs(self) -> None:
        for nd in self.pair_nodes:
            nd.remove()
        self.pair_nodes, self.state.pairs = [], []

    def _stitch(self) -> None:
        from scanqc.registration import ParameterError

        scans = actions.stitchable(self.state)
        if len(scans) < 2:
            raise ParameterError("make at least two scans visible to stitch them")
        req = build(StitchRequest, fuse=self.h.fuse.value, method=self.h.stitch_method.value)

        def work():
            out = actions.stitch_items(self.state, scans, req, on_progress=self.say)
            with self.lock:
                for it in out.moved:
                    self.show_pose(it)
            self.h.stitch_info.content = scene.stitch_text(out.result)
            if out.mesh is not None:
                self.add_geometry(out.mesh, name=f"fused-{out.result.mesh.name}", kind="mesh")
            self.frame_view()
            self.notify("Stitch " + out.result.status, out.result.reason, error=out.result.status == "failed")

        self.run_job("stitch", work)
