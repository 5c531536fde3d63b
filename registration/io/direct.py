"""Big output files written around the page cache (``O_DIRECT``), where the system allows it.

A deviation map of ten million points is hundreds of MB (deviations.csv 460 MB, deviation.ply
200 MB). Written through the page cache, every byte is first copied into a freshly allocated cache
page; on the virtual machines this project runs on, a guest page not touched for a few seconds is
backed again by the host on first touch, and that copy ran at ~110 MB/s (``dd bs=4M`` of 460 MB:
4.1 s, 97 % of it in the kernel's ``copy_folio_from_iter_atomic``; with ``oflag=direct`` 0.30 s).
On a machine with a slow disk it is the other way round: a buffered write returns once copied and
the disk catches up later, a direct one waits for the disk. So :class:`BigFile` measures as it goes:
each full buffer goes the way that has taken less time so far, the other way tried again now and
then (whole aligned blocks from one reused, page-aligned buffer; the unaligned tail through the
cache). Where the file system refuses direct I/O (some network file systems) or a
direct write fails, it carries on buffered, losing nothing. Files under ``DIRECT_MIN`` bytes are
never worth it and are written as usual by their callers.
"""

from __future__ import annotations

import errno
import mmap
import os
import time

_clock = time.perf_counter  # the probe's clock (a test stands in for it)

ALIGN = 4096  # the largest logical block size of common devices: offsets, sizes and the buffer aligned to it
BUFFER = 8 << 20  # bytes sent per direct write
DIRECT_MIN = 32 << 20  # expected file size from which callers use BigFile
EXPLORE = 6  # the slower way is tried again every EXPLORE x (its cost / the faster's) full buffers


class BigFile:
    """``with BigFile(path) as f: f.write(data)``: a binary file created (or truncated) at ``path``.
    ``direct``: whether the last block went directly; ``allowed``: whether direct I/O may still be
    used (False where the file system refused it)."""

    def __init__(self, path: str | os.PathLike, *, buffer: int = BUFFER) -> None:
        self.path = os.fspath(path)
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0)
        o_direct = getattr(os, "O_DIRECT", 0)
        self.direct = bool(o_direct)
        try:
            self._fd = os.open(self.path, flags | o_direct, 0o644) if o_direct else os.open(self.path, flags, 0o644)
        except OSError as e:
            if e.errno not in (errno.EINVAL, errno.EOPNOTSUPP):
                raise
            self._fd, self.direct = os.open(self.path, flags, 0o644), False
        size = max(ALIGN, buffer // ALIGN * ALIGN)
        self._buf = mmap.mmap(-1, size)  # anonymous: page-aligned, as direct I/O needs
        self._view = memoryview(self._buf)
        self._used = 0
        self.allowed = self.direct  # False once the file system refused direct I/O
        self._cost = {False: None, True: None}  # seconds a full buffer took, each way (a running mean)
        self._n = 0

    def write(self, data) -> None:
        """Append ``data`` (bytes or any C-contiguous buffer)."""
        src = memoryview(data).cast("B")
        while len(src):
            k = min(len(src), len(self._view) - self._used)
            self._view[self._used : self._used + k] = src[:k]
            self._used += k
            src = src[k:]
            if self._used == len(self._view):
                self._flush_full()

    def _flush_full(self) -> None:
        """A full buffer out, the way that has taken less time so far. Each way is timed on its first
        buffer; then the slower one is tried again every ``EXPLORE`` x (its cost / the faster's, 1 to 16)
        buffers, because the cache's cost changes as a write goes on (its first MB often land on pages
        just freed, cheap, the rest not): the choice follows what the machine does now."""
        if not self.allowed:
            self._flush(self._used)
            return
        untimed = [w for w in (False, True) if self._cost[w] is None]
        way = untimed[0] if untimed else min((False, True), key=lambda w: self._cost[w])
        self._n += 1
        if not untimed:  # the slower way again now and then: the more often, the closer the two
            ratio = self._cost[not way] / max(self._cost[way], 1e-9)
            if self._n % (EXPLORE * min(int(ratio), 16)) == 0:
                way = not way
        if way != self.direct:
            self._set_direct(way)
        t = _clock()
        self._flush(self._used)
        if self.direct == way:  # not refused midway
            dt = _clock() - t
            self._cost[way] = dt if self._cost[way] is None else 0.5 * (self._cost[way] + dt)

    def _flush(self, n: int) -> None:
        """Write the first ``n`` buffered bytes (a multiple of ALIGN while direct) and keep the rest."""
        done = 0
        while done < n:
            try:
                done += os.write(self._fd, self._view[done:n])
            except OSError as e:
                if not self.direct or e.errno != errno.EINVAL:
                    raise
                self._set_direct(False)  # refused at write time: the same bytes, through the cache
                self.allowed = False
        rest = self._used - n
        self._view[:rest] = self._view[n : self._used]
        self._used = rest

    def _set_direct(self, on: bool) -> None:
        import fcntl

        flags = fcntl.fcntl(self._fd, fcntl.F_GETFL)
        fcntl.fcntl(self._fd, fcntl.F_SETFL, flags | os.O_DIRECT if on else flags & ~os.O_DIRECT)
        self.direct = on

    def close(self) -> None:
        """Write what is buffered (the aligned part directly, the tail through the cache) and close."""
        if self._fd < 0:
            return
        try:
            whole = self._used // ALIGN * ALIGN if self.direct else self._used
            if whole:
                self._flush(whole)
            if self._used:
                if self.direct:
                    self._set_direct(False)
                self._flush(self._used)
        finally:
            os.close(self._fd)
            self._fd = -1
            self._view.release()
            self._buf.close()

    def __enter__(self) -> BigFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_output(path: str | os.PathLike, expected_bytes: int):
    """A binary file to write ``expected_bytes`` or so: a :class:`BigFile` from ``DIRECT_MIN`` on, a
    plain buffered file below it."""
    return BigFile(path) if expected_bytes >= DIRECT_MIN else open(path, "wb")
