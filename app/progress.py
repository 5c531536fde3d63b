"""One progress-bar wrapper for the CLI: the library reports (stage, fraction, message), this draws it on stderr."""

from __future__ import annotations

import sys


class StderrProgress:
    """tqdm bar on stderr driven by the library's ``on_progress(stage, fraction, message)`` callback."""

    def __init__(self, enabled: bool = True) -> None:
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=100,
                file=sys.stderr,
                unit="%",
                leave=False,
                dynamic_ncols=True,
                bar_format="{desc:<40.40}|{bar}| {n:.0f}% {elapsed}",
            )

    def __call__(self, stage: str, fraction: float, message: str) -> None:
        if self._bar is None:
            return
        self._bar.set_description_str(f"{stage}: {message}")
        self._bar.n = round(100 * min(max(fraction, 0.0), 1.0))
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
