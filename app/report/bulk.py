"""deviations.csv and deviation.ply started the moment an inspection's deviations are final.

At ten million points the two files are ~660 MB and take a core for about a second; the statistics,
verdict, worst regions and report figures that follow need another. So the command's inspection
hands its final arrays over (``registration.inspect``'s ``on_deviations``) and the files are written
beside the rest of the work, into the outputs' staging folder (:func:`app.outputs.staged`: all or
nothing, as before). :func:`app.report.writers.write_all` then only waits for them; it writes them
itself wherever they were not started here (a failed inspection never starts them)."""

from __future__ import annotations

import sys
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from pathlib import Path

CSV, PLY = "deviations.csv", "deviation.ply"


class EarlyBulk:
    """The bulk files of one inspection into ``out``, written on their own threads into the outputs'
    staging folder (``folder``: None until :meth:`start`; nothing is created before, so an inspection
    that raises leaves nothing behind)."""

    def __init__(self, out, *, csv: bool, color_range, tolerance) -> None:
        self.out, self.csv, self.color_range, self.tolerance = out, csv, color_range, tolerance
        self.folder: Path | None = None
        self._stage = ExitStack()
        self._pool: ThreadPoolExecutor | None = None
        self._arrays: tuple = ()
        self._futures: list[Future] = []

    def start(self, X, deviations, sign_uncertain, deformation) -> None:
        """Start writing deviation.ply (and deviations.csv) of these arrays (``inspect``'s ``on_deviations``)."""
        from ..outputs import staged
        from .writers import write_csv, write_ply

        if self._pool is not None:
            return
        self.folder = self._stage.enter_context(staged(self.out))
        self._pool = ThreadPoolExecutor(2, thread_name_prefix="scanqc-bulk")
        self._arrays = (X, deviations, sign_uncertain)
        self._futures = [self._pool.submit(write_ply, self.folder / PLY, X, deviations, sign_uncertain, self.tolerance,
                                           self.color_range, deformation=deformation)]
        if self.csv:
            self._futures.append(self._pool.submit(write_csv, self.folder / CSV, X, deviations))

    def take(self, result, at: dict, color_range) -> list[Future] | None:
        """The running writes, when they are this result's files at these paths; None (write them anew)
        otherwise, once what was started is out of the way."""
        X, dev, unc = self._arrays or (None, None, None)
        same = (result.ok and result.points_cad is X and result.deviations is dev and result.sign_uncertain is unc
                and result.tolerance == self.tolerance and color_range == self.color_range)
        paths = self.folder is not None and at.get("ply") == self.folder / PLY and (at.get("csv") == self.folder / CSV) == self.csv
        if same and paths:
            return self._futures
        self._wait()
        return None

    def _wait(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def close(self, exc_info=(None, None, None)) -> None:
        """Wait for what is still being written, then commit the staging folder (or, after an error, remove it)."""
        try:
            self._wait()
        finally:
            self._stage.__exit__(*exc_info)


@contextmanager
def early_bulk(out, *, csv: bool, color_range, tolerance):
    """An :class:`EarlyBulk` around an inspection (its ``start`` is the inspection's ``on_deviations``) and its
    :func:`write_all` into ``out``: committed when the block ends without an error."""
    bulk = EarlyBulk(out, csv=csv, color_range=color_range, tolerance=tolerance)
    try:
        yield bulk
    except BaseException:
        bulk.close(sys.exc_info())
        raise
    bulk.close()
