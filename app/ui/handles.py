"""What every panel of a tab shares on screen: the top lines (the current verdict, the progress bar, the
activity line) and the click action; and the option lists the panels' controls offer. Each panel builds and
owns its own controls (:mod:`.inspect_panel`, :mod:`.align_panel`, :mod:`.files_panel`, ...)."""

from __future__ import annotations

from dataclasses import dataclass

UNITS = ["auto", "mm", "cm", "m", "inch", "ft", "um"]
CLICK_ACTIONS = ["none", "callout", "pick pair"]


@dataclass
class TopHandles:
    status: object  # the current verdict, always true (actions report in notifications and "activity")
    progress: object
    activity: object


def build_top(gui) -> TopHandles:
    """The theme and the lines above the tabs."""
    gui.configure_theme(
        control_layout="fixed", control_width="large", show_share_button=False, brand_color=(20, 110, 180)
    )
    gui.add_markdown("## ScanQC")
    return TopHandles(
        status=gui.add_markdown("**No inspection yet.** Load a scan and its CAD, then *Run inspection*."),
        progress=gui.add_progress_bar(0.0, visible=False),
        activity=gui.add_markdown(""),
    )


def refresh_dropdown(dd, options: list[str]) -> None:
    """New options for a selector, keeping its value when it is still among them."""
    options = options or ["-"]
    cur = dd.value
    dd.options = options
    if cur in options:
        dd.value = cur
