"""The REST API end to end against a real `scanqc serve` process (UI + API): upload -> poll ->
report, bad input over the wire, and restart survival (killed during a job and after one,
restarted on the same data folder)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from pathlib import Path

import pytest

from .conftest import SAMPLES

pytestmark = pytest.mark.slow  # a real server process

httpx = pytest.importorskip("httpx")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
        except OSError:
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _start(data: Path, port: int) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("scanqc")
    p = subprocess.Popen(
        [
            str(exe),
            "serve",
            "--port",
            str(_free_port()),
            "--api-port",
            str(port),
            "--data-dir",
            str(data),
            "--max-upload-mb",
            "3",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=False,
    )
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2).read()
            return p
        except OSError:
            time.sleep(0.3)
    p.kill()
    raise RuntimeError(p.stdout.read())


def _submit(base: str) -> str:
    files = {
        "scan": ("featuretype_scan.ply", (SAMPLES / "scans" / "featuretype_scan.ply").read_bytes()),
        "cad": ("featuretype.STL", (SAMPLES / "cad" / "featuretype.STL").read_bytes()),
    }
    r = httpx.post(f"{base}/api/inspections", files=files, data={"tolerance": "0.004"}, timeout=60)
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _wait(base: str, job_id: str, timeout: float = 180) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = httpx.get(f"{base}/api/inspections/{job_id}", timeout=30).json()
        if job["status"] in ("done", "failed"):
            return job
        time.sleep(0.5)
    raise AssertionError(job)


def test_real_server_job_and_restart_survival(tmp_path):
    data = tmp_path / "data"
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    server = _start(data, port)
    try:
        done_id = _submit(base)
        job = _wait(base, done_id)
        assert job["status"] == "done" and job["verdict"] == "fail"
        html = httpx.get(f"{base}/api/inspections/{done_id}/report.html", timeout=30)
        assert html.status_code == 200 and "Sign-off" in html.text
        # bad input over the wire: 4xx with a message
        cad = ("c.stl", (SAMPLES / "cad" / "featuretype.STL").read_bytes())
        big = httpx.post(
            f"{base}/api/inspections",
            files={"scan": ("s.ply", b"0" * (4 << 20)), "cad": cad},
            data={"tolerance": "0.1"},
            timeout=60,
        )
        assert big.status_code == 413 and "limit" in big.json()["detail"]
        odd = httpx.post(
            f"{base}/api/inspections",
            files={"scan": ("s.exe", b"MZ"), "cad": cad},
            data={"tolerance": "0.1"},
            timeout=60,
        )
        assert odd.status_code == 415
        neg = httpx.post(
            f"{base}/api/inspections",
            files={"scan": ("s.ply", b"ply"), "cad": cad},
            data={"tolerance": "-2"},
            timeout=60,
        )
        assert neg.status_code == 422
        # a second job, killed with the server while it runs
        running_id = _submit(base)
        deadline = time.time() + 60
        while httpx.get(f"{base}/api/inspections/{running_id}", timeout=30).json()["status"] != "running":
            assert time.time() < deadline
            time.sleep(0.1)
        workers = _children(server.pid)  # the orphans-to-be: one of them runs the job
        assert workers
        server.send_signal(signal.SIGKILL)
        server.wait(30)
        server = _start(data, port)
        listing = httpx.get(f"{base}/api/inspections", timeout=30).json()
        ids = [j["id"] for j in listing["items"]]
        assert ids == [running_id, done_id]  # newest first, nothing lost
        again = httpx.get(f"{base}/api/inspections/{done_id}", timeout=30).json()
        assert again["status"] == "done" and again["result"]["stats"]["n"] == 52787
        assert httpx.get(f"{base}/api/inspections/{done_id}/report.pdf", timeout=30).content[:4] == b"%PDF"
        lost = httpx.get(f"{base}/api/inspections/{running_id}", timeout=30).json()
        assert lost["status"] == "failed" and "server stopped" in lost["error"]
        # an orphaned worker must not overwrite the verdict of the restarted server: once every one has
        # stopped (the running one at its next report, an idle one within a second), the verdict stands
        deadline = time.time() + 120
        while any(_alive(w) for w in workers):
            assert time.time() < deadline, "an orphaned worker outlived its server"
            time.sleep(0.2)
        assert httpx.get(f"{base}/api/inspections/{running_id}", timeout=30).json()["status"] == "failed"
        assert httpx.get(f"{base}/api/inspections/{uuid.uuid4().hex}", timeout=30).status_code == 404
    finally:
        server.kill()
        server.wait(30)
