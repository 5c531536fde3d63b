"""The web UI (viser): load, stitch, align, inspect and export in the browser.

- :mod:`.state`    one tab's state (items, undo history, inspection, callouts, picks), no viser
- :mod:`.actions`  what the buttons do: request models in, library calls, state updated, no viser
- :mod:`.workspace` one browser tab: the shared state and scene, its worker thread, progress and notifications
- the panels, each owning its controls and its slice of the view: :mod:`.inspect_panel` (with
  :mod:`.callouts`), :mod:`.align_panel` (Align, Stitch), :mod:`.files_panel`, :mod:`.production`,
  :mod:`.export_panel`; :mod:`.lod` the level of detail
- :mod:`.scene` draws, :mod:`.gdt_view` the GD&T tables, :mod:`.app` makes a workspace per tab

Every computation is a library function or a shared task; nothing is computed only in the UI.
"""
