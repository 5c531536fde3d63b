"""The tab's controls as typed handles: one dataclass field per widget, built in one place. Callbacks
are attached by the workspace; nothing here computes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.registration.config import GLOBALS, METHODS

UNITS = ["auto", "mm", "cm", "m", "inch", "ft", "um"]
REPORT_LABELS = (
    ("part", "Part / serial"),
    ("operator", "Operator"),
    ("instrument", "Instrument"),
    ("drawing_revision", "Drawing revision"),
)
EXPORTS = (
    ("Download report.html", "html"),
    ("Download report.pdf", "pdf"),
    ("Download deviations.csv", "csv"),
    ("Download deviation.ply", "ply"),
)


@dataclass
class Handles:
    status: object  # the current verdict, always true (actions report in notifications and "activity")
    progress: object
    activity: object
    # Inspect
    scan_sel: object
    cad_sel: object
    scan_units: object
    cad_units: object
    tol: object
    pass_pct: object
    flexible: object
    run_inspection: object
    range: object
    verdict: object
    colorbar: object
    legend: object  # a floating window over the 3-D view: the colour bar and what the colours mean
    legend_bar: object
    legend_text: object
    hist: object
    gdt: object  # GD&T and sizes of a STEP part (markdown tables)
    features: object  # the measured features, in a folder closed at first
    section_text: object
    add_section: object
    section_info: object
    section_image: object
    details_box: object
    details: object
    regions_folder: object
    callout_info: object
    callout_number: object
    remove_callout: object
    clear_callouts: object
    report_fields: dict
    # Align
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
    # Stitch
    fuse: object
    stitch_method: object
    stitch: object
    stitch_info: object
    # Files
    upload: object
    path_text: object
    open_path: object
    frame_all: object
    items_folder: object
    # Production
    plan_name: object
    save_plan: object
    plan_sel: object
    run_plan: object
    trends_info: object
    trend_char: object
    trend_plot: object
    # Export
    downloads: dict
    download_mesh: object
    views: dict
    click_mode: object


def _features_folder(gui) -> dict:
    with gui.add_folder("Features", expand_by_default=False):
        return {"features": gui.add_markdown("")}


def build_handles(gui, *, max_upload_bytes: int, empty_histogram) -> Handles:
    """Lay out the tab's panel (tabs Inspect, Align, Stitch, Files, Production, Export) and return its handles."""
    gui.configure_theme(
        control_layout="fixed", control_width="large", show_share_button=False, brand_color=(20, 110, 180)
    )
    gui.add_markdown("## ScanQC")
    h: dict = {
        "status": gui.add_markdown("**No inspection yet.** Load a scan and its CAD, then *Run inspection*."),
        "progress": gui.add_progress_bar(0.0, visible=False),
        "activity": gui.add_markdown(""),
    }
    legend = gui.add_panel(visible=False)
    with legend.add_tab("Legend"):
        h.update(
            legend=legend,
            legend_bar=gui.add_image(np.full((24, 256, 3), 255, np.uint8), label="deviation"),
            legend_text=gui.add_markdown(""),
        )
    legend.float(x=16, y=16, width=360)
    tabs = gui.add_tab_group()
    with tabs.add_tab("Inspect"):
        h.update(
            scan_sel=gui.add_dropdown("Scan", options=["-"], initial_value="-"),
            cad_sel=gui.add_dropdown("CAD", options=["-"], initial_value="-"),
            scan_units=gui.add_dropdown("Scan units", options=UNITS, initial_value="auto"),
            cad_units=gui.add_dropdown("CAD units", options=UNITS, initial_value="auto"),
            tol=gui.add_number("Tolerance +/-", initial_value=0.1, min=1e-9, step=0.001),
            pass_pct=gui.add_number("Pass at % within", initial_value=99.5, min=0.1, max=100.0, step=0.1),
            flexible=gui.add_checkbox("Flexible part (bend taken out)", initial_value=False),
            run_inspection=gui.add_button("Run inspection"),
            range=gui.add_number("Colour range +/-", initial_value=0.2, min=1e-9, step=0.001),
            verdict=gui.add_markdown(""),
            details_box=gui.add_checkbox("Show details", initial_value=False),
            details=gui.add_markdown("", visible=False),
            colorbar=gui.add_image(np.full((24, 256, 3), 255, np.uint8), label="deviation", visible=False),
            hist=gui.add_plotly(empty_histogram, aspect=0.8, visible=False),
            gdt=gui.add_markdown(""),
            **_features_folder(gui),
            section_text=gui.add_text(
                "Section plane", initial_value="z=0", hint="z=12.5 or px,py,pz,nx,ny,nz (CAD frame)"
            ),
            add_section=gui.add_button("Add section"),
            section_info=gui.add_markdown(""),
            section_image=gui.add_image(np.full((24, 256, 3), 255, np.uint8), label="section", visible=False),
            regions_folder=gui.add_folder("Worst regions"),
            callout_info=gui.add_markdown(""),
            callout_number=gui.add_number("Callout #", initial_value=1, min=1, step=1),
            remove_callout=gui.add_button("Remove callout"),
            clear_callouts=gui.add_button("Clear callouts"),
        )
        with gui.add_folder("Report details", expand_by_default=False):
            h["report_fields"] = {k: gui.add_text(label, initial_value="") for k, label in REPORT_LABELS}
    with tabs.add_tab("Align"):
        h.update(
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
    with tabs.add_tab("Stitch"):
        gui.add_markdown(
            "Stitches the **ticked scans** (*Include in stitch* in Files; CAD and meshes are not scans) in the "
            "first one's frame. A scan that cannot be used is left out, with the reason."
        )
        h.update(
            fuse=gui.add_dropdown("Fusion", options=["tsdf", "poisson", "none"], initial_value="tsdf"),
            stitch_method=gui.add_dropdown("ICP method ", options=list(METHODS), initial_value="point_to_plane"),
            stitch=gui.add_button("Stitch ticked scans"),
            stitch_info=gui.add_markdown(""),
        )
    with tabs.add_tab("Files"):
        h.update(
            upload=gui.add_upload_button(
                "Upload scan or CAD",
                hint=f"up to {max_upload_bytes // 2**20} MB; a .zip of an RGB-D folder is reconstructed",
            ),
            path_text=gui.add_text("Path on server", initial_value=""),
            open_path=gui.add_button("Open path"),
            frame_all=gui.add_button("Frame all"),
        )
        h["views"] = {name: gui.add_button(f"View: {name}") for name in ("isometric", "top", "front", "right")}
        h["items_folder"] = gui.add_folder("Loaded items")
    with tabs.add_tab("Production"):
        gui.add_markdown(
            "A **plan** keeps the Inspect tab's settings and its CAD; running it on a scan keeps the part's "
            "results, and the plan's **trends** show every characteristic part by part (Nelson alarms)."
        )
        h.update(
            plan_name=gui.add_text("Plan name", initial_value="", hint="default: the CAD's name"),
            save_plan=gui.add_button("Save as plan"),
            plan_sel=gui.add_dropdown("Plan", options=["-"], initial_value="-"),
            run_plan=gui.add_button("Run plan on the scan"),
            trends_info=gui.add_markdown(""),
            trend_char=gui.add_dropdown("Characteristic", options=["-"], initial_value="-"),
            trend_plot=gui.add_plotly(empty_histogram, aspect=0.6, visible=False),
        )
    with tabs.add_tab("Export"):
        gui.add_markdown("Reports of the current inspection (with its callouts).")
        h["downloads"] = {key: gui.add_button(label) for label, key in EXPORTS}
        h["download_mesh"] = gui.add_button("Download the fused mesh (PLY)")
    h["click_mode"] = gui.add_dropdown(
        "Click action", options=["none", "callout", "pick pair"], initial_value="callout"
    )
    return Handles(**h)
