"""Chunked uploads over HTTP from the UI's page to the tab that asked for them.

The browser tab's page sends a file in chunks to the API server of the same process
(``POST /api/ui-uploads/{key}?name=&size=&offset=``, see :mod:`scanqc.app.api.ui_uploads`); ``key`` is a
secret the tab's workspace registered here and showed only to its own page. Each chunk goes to
disk as it arrives (nothing is buffered whole), a chunk must start where the last one ended (a
retried chunk is answered with what was received, so the page resumes there), and the file is
handed to its tab when its last byte is in. Neither the UI nor the API is imported here."""

from __future__ import annotations

import secrets
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol


class UploadRefused(Exception):
    """A chunk that cannot be taken: ``status`` is the HTTP status the API answers with."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class UploadSink(Protocol):
    """What a tab gives the inbox: where a file goes, how far it got, and what to do with it."""

    def upload_path(self, name: str) -> Path: ...

    def upload_progress(self, name: str, received: int, size: int) -> None: ...

    def upload_done(self, path: Path, name: str) -> None: ...

    def upload_refused(self, name: str, reason: str) -> None: ...


@dataclass
class _Transfer:
    name: str
    size: int
    path: Path
    received: int = 0


@dataclass
class _Slot:
    sink: UploadSink
    lock: threading.Lock = field(default_factory=threading.Lock)
    transfer: _Transfer | None = None
    finished: tuple = ()  # (name, size) of the last file handed over: its last chunk again is answered done


class UploadInbox:
    """Per-tab keys to the tabs' upload sinks; one transfer at a time per tab (a new file starts over)."""

    def __init__(self, max_bytes: int, *, ui_port: int | None = None) -> None:
        self.max_bytes = int(max_bytes)
        self.ui_port = ui_port  # the page's origin must be on this port (the API answers it, CORS)
        self._slots: dict[str, _Slot] = {}
        self._lock = threading.Lock()

    def register(self, sink: UploadSink) -> str:
        key = secrets.token_urlsafe(24)
        with self._lock:
            self._slots[key] = _Slot(sink)
        return key

    def unregister(self, key: str) -> None:
        with self._lock:
            slot = self._slots.pop(key, None)
        if slot is not None and slot.transfer is not None:
            slot.transfer.path.unlink(missing_ok=True)

    def _slot(self, key: str) -> _Slot:
        with self._lock:
            slot = self._slots.get(key)
        if slot is None:
            raise UploadRefused(404, "no such upload (the page's tab is gone: reload the page)")
        return slot

    def receive(self, key: str, name: str, size: int, offset: int, data: bytes) -> dict:
        """Take one chunk; returns ``received`` (bytes on disk so far) and ``done``."""
        slot = self._slot(key)
        with slot.lock:
            if offset == 0:
                self._start(slot, name, size)
            t = slot.transfer
            if t is None and slot.finished == (name, size) and offset + len(data) == size:
                return {"received": size, "done": True}  # its answer was lost and the page asks again
            if t is None or t.name != name or t.size != size:
                raise UploadRefused(409, f"{name}: no upload of this file is under way (start it again)")
            if offset != t.received:  # a retry of a chunk already in, or one sent too early
                return {"received": t.received, "done": False}
            if t.received + len(data) > t.size:
                self._drop(slot, f"more than the {t.size:,} bytes announced")
                raise UploadRefused(400, f"{name}: more than the {t.size:,} bytes announced")
            with open(t.path, "r+b") as fh:
                fh.seek(offset)
                fh.write(data)
            t.received += len(data)
            slot.sink.upload_progress(t.name, t.received, t.size)
            if t.received < t.size:
                return {"received": t.received, "done": False}
            slot.transfer, slot.finished = None, (t.name, t.size)
        slot.sink.upload_done(t.path, t.name)
        return {"received": t.received, "done": True}

    def _start(self, slot: _Slot, name: str, size: int) -> None:
        if slot.transfer is not None:  # a new file replaces an unfinished one
            slot.transfer.path.unlink(missing_ok=True)
            slot.transfer = None
        slot.finished = ()
        if not name or len(name) > 255:
            raise UploadRefused(400, "an upload needs a file name (at most 255 characters)")
        if size <= 0:
            slot.sink.upload_refused(name, "the file is empty")
            raise UploadRefused(400, f"{name} is empty")
        if size > self.max_bytes:
            reason = f"{name} is {size / 2**20:.0f} MB; the limit is {self.max_bytes / 2**20:.0f} MB"
            slot.sink.upload_refused(name, reason)
            raise UploadRefused(413, reason)
        path = slot.sink.upload_path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
        slot.transfer = _Transfer(name, size, path)

    def _drop(self, slot: _Slot, reason: str) -> None:
        t = slot.transfer
        slot.transfer = None
        if t is not None:
            t.path.unlink(missing_ok=True)
            slot.sink.upload_refused(t.name, reason)
