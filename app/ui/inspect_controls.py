"""The Inspect tab's controls: its widgets built in order (the legend over the view too), as one handles object
the panel wires; no behaviour here."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.app.ui import scene
from scanqc.app.ui.handles import UNITS
from scanqc.registration.inspection.statistics import Tolerance

RULES = ("simple", "iso14253")  # the request model's DecisionRule: the drawing's values with or without U
REPORT_LABELS = (
    ("part", "Part / serial"),
    ("operator", "Operator"),
    ("instrument", "Instrument"),
    ("drawing_revision", "Drawing revision"),
)


@dataclass
class InspectHandles:
    scan_sel: object
    cad_sel: object
    scan_units: object
    cad_units: object
    band_unit: object  # the unit the tolerance and colour range are in (the CAD's)
    tol: object
    pass_pct: object
    excursion: object  # k: no point beyond k x band (0: off)
    excursion_size: object  # with k: only a region larger than this fails (0: any point)
    rule: object  # the decision rule of the drawing's characteristics
    standard: object  # how sizes are measured (iso: least squares, asme: the actual mating envelope)
    flexible: object
    run_inspection: object
    range: object
    verdict: object
    details_box: object
    details: object
    colorbar: object
    hist: object
    gdt: object  # GD&T and sizes of a STEP part (markdown tables)
    features: object  # the measured features, in a folder closed at first
    section_text: object
    add_section: object
    section_info: object
    section_image: object
    regions_folder: object
    callout_info: object
    callout_number: object
    remove_callout: object
    clear_callouts: object
    report_fields: dict
    legend: object  # a floating window over the 3-D view: the colour bar and what the colours mean
    legend_bar: object
    legend_text: object


def build_legend(gui) -> dict:
    """The floating legend over the 3-D view (built before the tabs: it is no tab's)."""
    legend = gui.add_panel(visible=False)
    with legend.add_tab("Legend"):
        out = {
            "legend": legend,
            "legend_bar": gui.add_image(np.full((24, 256, 3), 255, np.uint8), label="deviation"),
            "legend_text": gui.add_markdown(""),
        }
    legend.float(x=-16, y=-16, width=360)  # bottom right: clear of the notifications (top left) and the axes
    return out


def _blank(label: str, **kw):
    return {"image": np.full((24, 256, 3), 255, np.uint8), "label": label, **kw}


def build_inspect(gui, legend: dict) -> InspectHandles:
    h = dict(
        scan_sel=gui.add_dropdown("Scan", options=["-"], initial_value="-"),
        cad_sel=gui.add_dropdown("CAD", options=["-"], initial_value="-"),
        scan_units=gui.add_dropdown("Scan units", options=UNITS, initial_value="auto"),
        cad_units=gui.add_dropdown("CAD units", options=UNITS, initial_value="auto"),
        band_unit=gui.add_markdown(""),
        tol=gui.add_number("Tolerance +/-", initial_value=0.1, min=1e-9, step=0.001),
        pass_pct=gui.add_number("Pass at % within", initial_value=99.5, min=0.1, max=100.0, step=0.1),
        excursion=gui.add_number(
            "Fail beyond k x band", initial_value=0.0, min=0.0, step=0.5, hint="0: off; 2: no point past twice a limit"
        ),
        excursion_size=gui.add_number(
            "Region allowed", initial_value=0.0, min=0.0, step=0.01, hint="0: any point fails; else a larger region"
        ),
        rule=gui.add_dropdown("Decision rule", options=RULES, initial_value=RULES[0]),
        standard=gui.add_dropdown(
            "Sizes by", options=("iso", "asme"), initial_value="iso", hint="iso: least squares; asme: mating envelope"
        ),
        flexible=gui.add_checkbox("Flexible part (bend taken out)", initial_value=False),
        run_inspection=gui.add_button("Run inspection"),
        range=gui.add_number("Colour range +/-", initial_value=0.2, min=1e-9, step=0.001),
        verdict=gui.add_markdown(""),
        details_box=gui.add_checkbox("Show details", initial_value=False),
        details=gui.add_markdown("", visible=False),
        colorbar=gui.add_image(**_blank("deviation", visible=False)),
        hist=gui.add_plotly(scene.histogram(np.zeros(1), Tolerance.symmetric(0.1), 0.2), aspect=0.8, visible=False),
        gdt=gui.add_html(""),
    )
    with gui.add_folder("Features", expand_by_default=False):
        h["features"] = gui.add_markdown("")
    h.update(
        section_text=gui.add_text("Section plane", initial_value="z=0", hint="z=12.5 or px,py,pz,nx,ny,nz (CAD frame)"),
        add_section=gui.add_button("Add section"),
        section_info=gui.add_markdown(""),
        section_image=gui.add_image(**_blank("section", visible=False)),
        regions_folder=gui.add_folder("Worst regions"),
        callout_info=gui.add_markdown(""),
        callout_number=gui.add_number("Callout #", initial_value=1, min=1, step=1),
        remove_callout=gui.add_button("Remove callout"),
        clear_callouts=gui.add_button("Clear callouts"),
    )
    with gui.add_folder("Report details", expand_by_default=False):
        h["report_fields"] = {k: gui.add_text(label, initial_value="") for k, label in REPORT_LABELS}
    return InspectHandles(**h, **legend)
