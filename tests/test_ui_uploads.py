"""The UI page's chunked HTTP uploads (scanqc.app.uploads + POST /api/ui-uploads/{key}) through FastAPI's
TestClient: a file in chunks arrives byte for byte, a retried chunk resumes, a lying or over-limit
upload is refused before its bytes are kept, the key is the only credential, CORS only for the UI's
own origin. (The real page doing it in Chromium: tests/test_ui_browser.py.)"""

from __future__ import annotations

import hashlib
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
from fastapi.testclient import TestClient

from scanqc.app.uploads import UploadInbox

UI_PORT = 8080


class Sink:
    """Stands in for a UI tab: records what the inbox tells it."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.progress, self.done, self.refused = folder, [], [], []
        self.arrived = threading.Event()

    def upload_path(self, name: str) -> Path:
        return self.folder / f"part-{name}"

    def upload_progress(self, name, received, size):
        self.progress.append((received, size))

    def upload_done(self, path, name):
        self.done.append((Path(path), name))
        self.arrived.set()

    def upload_refused(self, name, reason):
        self.refused.append(reason)


@pytest.fixture()
def served(tmp_path):
    from scanqc.app.api.app import create_app

    inbox = UploadInbox(3 * 2**20, ui_port=UI_PORT)
    app = create_app(
        data_dir=str(tmp_path / "api"), max_upload_mb=3, workers=1, host="127.0.0.1", token="s3cret", ui_inbox=inbox
    )
    sink = Sink(tmp_path)
    with TestClient(app, base_url="http://127.0.0.1:8000") as c:
        yield c, inbox, inbox.register(sink), sink


def _post(c, key, name, size, offset, data, origin=f"http://127.0.0.1:{UI_PORT}"):
    return c.post(
        f"/api/ui-uploads/{key}",
        params={"name": name, "size": size, "offset": offset},
        content=data,
        headers={"Origin": origin, "Content-Type": "application/octet-stream"},
    )


def test_a_file_in_chunks_arrives_whole_and_a_retried_chunk_resumes(served):
    c, _, key, sink = served
    data = np.random.default_rng(0).integers(0, 256, 2_500_000, dtype=np.uint8).tobytes()
    step, offset = 1 << 20, 0
    r = _post(c, key, "scan.ply", len(data), 0, data[:step])
    assert r.status_code == 200 and r.json() == {"received": step, "done": False}
    # the same chunk again (the page got no answer and retried): answered with what is in, not appended
    r = _post(c, key, "scan.ply", len(data), 0, data[:step])
    assert r.json() == {"received": step, "done": False}
    r = _post(
        c, key, "scan.ply", len(data), 0 + step * 2, data[2 * step :]
    )  # ahead of what is in: told where to resume
    assert r.json() == {"received": step, "done": False}
    offset = step
    while True:
        r = _post(c, key, "scan.ply", len(data), offset, data[offset : offset + step])
        assert r.status_code == 200, r.text
        if r.json()["done"]:
            break
        offset = r.json()["received"]
    assert sink.arrived.is_set()
    last = _post(c, key, "scan.ply", len(data), offset, data[offset:])  # the last answer lost: asked again
    assert last.json() == {"received": len(data), "done": True} and len(sink.done) == 1  # handed over once
    path, name = sink.done[0]
    assert name == "scan.ply" and hashlib.sha256(path.read_bytes()).digest() == hashlib.sha256(data).digest()
    assert [p for p, _ in sink.progress][-1] == len(data) and len(sink.progress) >= 3  # the tab's bar moved per chunk
    assert r.headers["access-control-allow-origin"] == f"http://127.0.0.1:{UI_PORT}"


def test_lying_oversized_and_empty_uploads_are_refused_and_nothing_is_kept(served, tmp_path):
    c, _, key, sink = served
    r = _post(c, key, "huge.ply", 4 * 2**20, 0, b"x" * 1000)
    assert r.status_code == 413 and "limit is 3 MB" in r.json()["detail"]
    assert not (tmp_path / "part-huge.ply").exists() and "limit" in sink.refused[-1]
    r = _post(c, key, "liar.ply", 1000, 0, b"x" * 1500)  # more bytes than it announced
    assert r.status_code == 400 and "more than the 1,000 bytes" in r.json()["detail"]
    assert not (tmp_path / "part-liar.ply").exists()
    r = _post(c, key, "liar.ply", 1000, 500, b"x" * 500)  # the dropped upload cannot be continued
    assert r.status_code == 409
    assert _post(c, key, "empty.ply", 0, 0, b"").status_code == 400
    r = _post(c, key, "big.ply", 2 * 2**20, 0, b"x" * (17 * 2**20))  # a chunk past 16 MB, whatever the file's size
    assert r.status_code == 413
    assert not sink.done


def test_the_key_is_the_credential_and_cors_is_for_the_ui_only(served):
    c, inbox, key, sink = served
    assert _post(c, "not-a-key", "a.ply", 10, 0, b"0123456789").status_code == 404
    assert c.get("/api/plans").status_code == 401  # the rest of the API still needs the token
    r = _post(c, key, "a.ply", 10, 0, b"0123456789", origin="http://evil.example:8080")
    assert (
        r.status_code == 200 and "access-control-allow-origin" not in r.headers
    )  # done, but no page elsewhere reads it
    r = _post(c, key, "b.ply", 10, 0, b"0123456789", origin="http://127.0.0.1:9999")
    assert "access-control-allow-origin" not in r.headers
    pre = c.options(
        f"/api/ui-uploads/{key}",
        headers={"Origin": f"http://127.0.0.1:{UI_PORT}", "Access-Control-Request-Method": "POST"},
    )
    assert pre.status_code == 204 and pre.headers["access-control-allow-origin"] == f"http://127.0.0.1:{UI_PORT}"
    inbox.unregister(key)  # the tab closed
    assert _post(c, key, "c.ply", 10, 0, b"0123456789").status_code == 404
