"""The Align and Stitch tabs: automatic (global + ICP) or ICP-only alignment of Moving onto Fixed, manual
pre-alignment (a transform gizmo, picked point pairs), undo; and the stitch of the ticked scans. Each button
builds its request and calls :mod:`.actions`; the panels only show the outcome."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.app.requests import AlignRequest, StitchRequest, build
from scanqc.app.ui import actions, scene
from scanqc.app.ui.handles import refresh_dropdown
from scanqc.registration import ParameterError
from scanqc.registration.config import GLOBALS, METHODS
from scanqc.registration.transforms import translation


@dataclass
class AlignHandles:
    moving: object
    fixed: object
    align_method: object
    align_global: object
    auto_align: object
    refine: object
    gizmo_box: object
    align_pairs: object
    clear_pairs: object
    undo: object
    align_info: object


def build_align(gui) -> AlignHandles:
    h = dict(
        moving=gui.add_dropdown("Moving", options=["-"], initial_value="-"),
        fixed=gui.add_dropdown("Fixed", options=["-"], initial_value="-"),
        align_method=gui.add_dropdown("ICP method", options=list(METHODS), initial_value="point_to_plane"),
        align_global=gui.add_dropdown("Start pose", options=list(GLOBALS), initial_value="ransac"),
        auto_align=gui.add_button("Auto align (global + ICP)"),
        refine=gui.add_button("Refine from current pose (ICP)"),
        gizmo_box=gui.add_checkbox("Move with gizmo", initial_value=False),
    )
    gui.add_markdown(
        "Pick pairs: set *Click action* to *pick pair*, click a point on Moving, then the same spot on Fixed; "
        "three or more pairs."
    )
    h.update(
        align_pairs=gui.add_button("Align from picked pairs"),
        clear_pairs=gui.add_button("Clear pairs"),
        undo=gui.add_button("Undo"),
        align_info=gui.add_markdown(""),
    )
    return AlignHandles(**h)


class AlignPanel:
    """The Align tab: its controls, the gizmo and the picked pairs' markers."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.h = build_align(ws.client.gui)
        self.gizmo = None
        self.pair_nodes: list = []
        h, g = self.h, ws.guard
        h.auto_align.on_click(lambda e: g(lambda: self._align(refine_only=False)))
        h.refine.on_click(lambda e: g(lambda: self._align(refine_only=True)))
        h.gizmo_box.on_update(lambda e: g(self._toggle_gizmo))
        h.align_pairs.on_click(lambda e: g(self._align_pairs))
        h.clear_pairs.on_click(lambda e: g(self._clear_pairs))
        h.undo.on_click(lambda e: g(self._undo))

    def items_changed(self, state) -> None:
        names, h = state.names(), self.h
        refresh_dropdown(h.moving, names)
        refresh_dropdown(h.fixed, names)
        if len(names) >= 2 and h.moving.value == h.fixed.value:
            h.moving.value, h.fixed.value = names[-1], names[0]

    def _pair_items(self):
        st = self.ws.state
        mv, fx = st.by_name(self.h.moving.value), st.by_name(self.h.fixed.value)
        if mv is fx:
            raise ParameterError("Moving and Fixed must be different items")
        return mv, fx

    def _undo(self) -> None:
        ws = self.ws
        with ws.lock:
            moved = ws.state.undo()
            if not moved:
                self.h.align_info.content = "Nothing to undo: no alignment step is recorded."
                ws.notify("Nothing to undo", "no alignment step recorded")
                return
            for it in moved:
                ws.show_pose(it)
            self.h.align_info.content = f"Undid one step ({len(moved)} item(s)); {len(ws.state.history)} left."

    def _align(self, *, refine_only: bool) -> None:
        ws, h = self.ws, self.h
        mv, fx = self._pair_items()
        config = build(AlignRequest, method=h.align_method.value, global_method=h.align_global.value).to_config()

        def work():
            r = actions.align_items(ws.state, mv, fx, refine_only=refine_only, on_progress=ws.say, config=config)
            lines = [
                f"**{r.status.upper()}** {mv.name} -> {fx.name}: {r.reason}",
                f"fitness {r.fitness:.3f}, inlier RMSE {r.inlier_rmse:.4g}, overlap {r.overlap:.3f}, "
                f"{r.timings['total_s']:.2f} s",
            ]
            if r.ok:
                with ws.lock:
                    ws.show_pose(mv)
            else:
                lines.append("Pose left unchanged: pre-align with the gizmo or picked pairs, then *Refine*.")
            h.align_info.content = "\n\n".join(lines)
            ws.notify("Alignment " + r.status, r.reason, error=not r.ok)

        ws.run_job("align", work)

    def _toggle_gizmo(self) -> None:
        ws = self.ws
        with ws.lock:
            if self.gizmo is not None:
                self.gizmo.remove()
                self.gizmo = None
            if not self.h.gizmo_box.value:
                return
            item = ws.state.by_name(self.h.moving.value)
            D = ws.state.display_T(item)
            scale = 0.3 * float(np.linalg.norm(np.ptp(item.points, axis=0)))
            self.gizmo = ws.client.scene.add_transform_controls(
                "/gizmo", scale=scale, wxyz=scene.wxyz(D[:3, :3]), position=D[:3, 3], depth_test=False
            )
            self.gizmo.on_update(self._gizmo_moved(item))

    def _gizmo_moved(self, item):
        ws, start = self.ws, {}

        def moved(event) -> None:
            with ws.lock:
                if event.phase == "start":
                    start["T"] = item.T.copy()
                D2 = scene.matrix(event.target.wxyz, event.target.position)
                ws.state.move(item, translation(ws.state.world_origin) @ D2 @ translation(-item.origin), record=False)
                ws.show_pose(item)
                if event.phase == "end" and "T" in start:
                    ws.state.push([(item.id, start.pop("T"))])

        return moved

    def pick_pair(self, event) -> None:
        ws = self.ws
        with ws.lock:
            st = ws.state
            mv, fx = self._pair_items()
            want_moving = st.wants_moving_pick()
            item = mv if want_moving else fx
            hit = actions.pick(item, st.world_origin, event.ray_origin, event.ray_direction)
            if hit is None:
                ws.notify("No point there", f"click on {item.name}")
                return
            st.add_pick(hit[1])
            r = 0.01 * float(np.linalg.norm(np.ptp(item.points, axis=0)))
            self.pair_nodes.append(
                ws.client.scene.add_icosphere(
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
        ws = self.ws
        with ws.lock:
            mv, _ = self._pair_items()
            n = len(ws.state.complete_pairs())
            res = actions.align_from_pairs(ws.state, mv)
            ws.show_pose(mv)
            self._clear_pairs()
            self.h.align_info.content = (
                f"Aligned {mv.name} from {n} pairs: residual RMS {np.sqrt(np.mean(res**2)):.4g}, "
                f"max {res.max():.4g}. *Refine from current pose* to finish with ICP."
            )

    def _clear_pairs(self) -> None:
        for nd in self.pair_nodes:
            nd.remove()
        self.pair_nodes, self.ws.state.pairs = [], []


@dataclass
class StitchHandles:
    will: object  # what a stitch would take now: the ticked scans, by name
    tick_all: object
    fuse: object
    stitch_method: object
    stitch: object
    stitch_info: object


class StitchPanel:
    """The Stitch tab: the ticked scans stitched in the first one's frame, the fused mesh an item."""

    def __init__(self, ws) -> None:
        self.ws = ws
        gui = ws.client.gui
        gui.add_markdown(
            "Stitches the **ticked scans** (*Include in stitch* in Files; CAD and meshes are not scans) in the "
            "first one's frame. A scan that cannot be used is left out, with the reason."
        )
        self.h = StitchHandles(
            will=gui.add_markdown(will_text([])),
            tick_all=gui.add_button("Tick all scans"),
            fuse=gui.add_dropdown("Fusion", options=["tsdf", "poisson", "none"], initial_value="tsdf"),
            stitch_method=gui.add_dropdown("ICP method ", options=list(METHODS), initial_value="point_to_plane"),
            stitch=gui.add_button("Stitch ticked scans"),
            stitch_info=gui.add_markdown(""),
        )
        self.h.stitch.on_click(lambda e: ws.guard(self._stitch))
        self.h.tick_all.on_click(lambda e: ws.guard(self._tick_all))

    def _tick_all(self) -> None:
        """Every loaded scan ticked (uploads never are by default: a part's scan is not a piece of a stitch)."""
        for it in list(self.ws.state.items.values()):
            if it.cloud is not None:
                self.ws.files.set_stitch(it, True)

    def items_changed(self, state) -> None:
        """The list of what a stitch takes, kept true as items come, go and are ticked."""
        self.h.will.content = will_text([it.name for it in actions.stitchable(state)])

    def _stitch(self) -> None:
        ws = self.ws
        scans = actions.stitchable(ws.state)
        if len(scans) < 2:
            raise ParameterError(
                "tick at least two scans to stitch them (Tick all scans, or Include in stitch in Files)"
            )
        req = build(StitchRequest, fuse=self.h.fuse.value, method=self.h.stitch_method.value)

        def work():
            out = actions.stitch_items(ws.state, scans, req, on_progress=ws.say)
            with ws.lock:
                for it in out.moved:
                    ws.show_pose(it)
            self.h.stitch_info.content = scene.stitch_text(out.result)
            fused = None
            if out.mesh is not None:
                fused = ws.add_geometry(out.mesh, name=f"fused-{out.result.mesh.name}", kind="mesh")
            ws.frame_view([fused] if fused is not None else None)  # the fused mesh, framed as it appears
            ws.notify("Stitch " + out.result.status, out.result.reason, error=out.result.status == "failed")

        ws.run_job("stitch", work)


def will_text(names: list[str]) -> str:
    if not names:
        return "*No scan ticked*: tick *Include in stitch* on the scans in Files."
    return f"**Will stitch {len(names)} scan{'s' if len(names) != 1 else ''}**: " + ", ".join(names)
