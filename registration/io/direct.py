"""Big output files written around the page cache (``O_DIRECT``), where the system allows it.

A deviation map of ten million points is hundreds of MB (deviations.csv 460 MB, deviation.ply
200 MB). Written through the page cache, every byte is first copied into a freshly allocated cache
page; on the virtual machines this project runs on, a guest page not touched for a few seconds is
backed again by the host on first touch, and that copy ran at ~110 MB/s (``dd bs=4M`` of 460 MB:
4.1 s, 97 % of it in the kernel's ``copy_folio_from_iter_atomic``; with ``oflag=direct`` 0.30 s).
:class:`BigFile` sends whole aligned blocks straight to the device from one reused, page-aligned
buffer and writes the unaligned tail through the cache; where the file system refuses direct I/O
(tmpfs, some network file systems) or a direct write fails, it carries on buffered, losing nothing.
Files under ``DIRECT_MIN`` bytes are never worth it and are written as usual by their callers.
"""

from __future__ import annotations

import errno
import mmap
import os

ALIGN = 4096  # the largest logical block size of common devices: offsets, sizes and the buffer aligned to it
BUFFER = 8 << 20  # bytes sent per direct write
DIRECT_MIN = 32 << 20  # expected file size from which callers use BigFile


class BigFile:
    """``with BigFile(path) as f: f.write(data)``: a binary file created (or truncated) at ``path``.
    ``direct`` says whether direct I/O is (still) in use."""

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

    def write(self, data) -> None:
        """Append ``data`` (bytes or any C-contiguous buffer)."""
        src = memoryview(data).cast("B")
        while len(src):
            k = min(len(src), len(self._view) - self._used)
            self._view[self._used:self._used + k] = src[:k]
            self._used += k
            src = src[k:]
            if self._used == len(self._view):
                self._flush(self._used)

    def _flush(self, n: int) -> None:
        """Write the first ``n`` buffered bytes (a multiple of ALIGN while direct) and keep the rest."""
        done = 0
        while done < n:
            try:
                done += os.write(self._fd, self._view[done:n])
            except OSError as e:
                if not self.direct or e.errno != errno.EINVAL:
                    raise
                self._buffered()  # refused at write time: the same bytes, through the cache
        rest = self._used - n
        self._view[:rest] = self._view[n:self._used]
        self._used = rest

    def _buffered(self) -> None:
        import fcntl

        fcntl.fcntl(self._fd, fcntl.F_SETFL, fcntl.fcntl(self._fd, fcntl.F_GETFL) & ~os.O_DIRECT)
        self.direct = False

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
                    self._buffered()
                self._flush(self._used)
        finally:
            os.close(self._fd)
            self._fd = -1
            self._view.release()
            self._buf.close()

    def __enter__(self) -> "BigFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_output(path: str | os.PathLike, expected_bytes: int):
    """A binary file to write ``expected_bytes`` or so: a :class:`BigFile` from ``DIRECT_MIN`` on, a
    plain buffered file below it."""
    return BigFile(path) if expected_bytes >= DIRECT_MIN else open(path, "wb")
