"""The web UI (viser): load, stitch, align, inspect and export in the browser, in three parts:

- :mod:`.handles`  the controls as typed handles, built in one place
- :mod:`.state`    one tab's state (items, undo history, inspection, callouts, picks), no viser
- :mod:`.actions`  what the buttons do: request models in, library calls, state updated, no viser

:mod:`.workspace` and :mod:`.panels` tie them to a browser tab (threads, progress, notifications),
:mod:`.scene` draws, :mod:`.app` makes a workspace per tab. Every computation is a ``registration``
function or a shared task; nothing is computed only in the UI.
"""
