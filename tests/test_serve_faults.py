"""`scanqc serve` beyond loopback and under faults, against real processes: the UI needs the token
(page and websocket), the browser passes it once and works; a killed worker fails its job and the
pool is replaced; nothing outlives a killed server, no temporary folder outlives a stopped one.

Beyond loopback means 127.0.0.2 here (a loopback-range address ScanQC treats as non-local)."""

from __future__ import annotations

import base64
import http.client
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import SAMPLES

pytestmark = pytest.mark.slow  # real server processes, killed and restarted

HOST, TOKEN = "127.0.0.2", "s3cret-token"
CHROMIUM = "/usr/bin/chromium"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait(cond, timeout: float, what: str):
    deadline = time.time() + timeout
    while time.time() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def served(tmp_path):
    port, api_port = _free_port(), _free_port()
    env = dict(os.environ, TMPDIR=str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    exe = Path(sys.executable).with_name("scanqc")
    proc = subprocess.Popen(
        [
            str(exe),
            "serve",
            "--host",
            HOST,
            "--port",
            str(port),
            "--api-port",
            str(api_port),
            "--token",
            TOKEN,
            "--data-dir",
            str(tmp_path / "data"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines = []
    while True:
        line = proc.stdout.readline()
        lines.append(line)
        if not line or "ScanQC API:" in line:
            break
    assert "ScanQC API:" in lines[-1], "".join(lines)
    yield proc, port, api_port, tmp_path
    if proc.poll() is None:
        proc.kill()
        proc.wait(30)


def _get(port, path, headers=None):
    c = http.client.HTTPConnection(HOST, port, timeout=30)
    c.request("GET", path, headers=headers or {})
    r = c.getresponse()
    return r.status, dict(r.getheaders()), r.read()


def _handshake(port, cookie: str | None) -> int:
    key = base64.b64encode(os.urandom(16)).decode()
    req = (
        f"GET / HTTP/1.1\r\nHost: {HOST}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: "
        f"{key}\r\n"
        f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: viser-v1\r\n"
        + (f"Cookie: {cookie}\r\n" if cookie else "")
        + "\r\n"
    )
    with socket.create_connection((HOST, port), timeout=30) as s:
        s.sendall(req.encode())
        return int(s.recv(200).split(b" ")[1])


def test_the_ui_beyond_loopback_needs_the_token(served):
    proc, port, api_port, _ = served
    assert _get(port, "/")[0] == 401
    assert _get(port, "/?token=wrong")[0] == 401
    assert _handshake(port, None) == 401
    status, headers, _ = _get(port, f"/?token={TOKEN}")
    assert status == 303 and headers["Location"] == "/" and "HttpOnly" in headers["Set-Cookie"]
    cookie = headers["Set-Cookie"].split(";")[0]
    assert TOKEN not in cookie  # a keyed digest, not the token
    status, _, body = _get(port, "/", {"Cookie": cookie})
    assert status == 200 and b"<html" in body.lower()
    assert _handshake(port, cookie) == 101
    assert _get(api_port, "/api/inspections")[0] == 401
    assert _get(api_port, "/api/inspections", {"Authorization": f"Bearer {TOKEN}"})[0] == 200


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium is not installed")
def test_a_browser_passes_the_token_once_and_the_ui_works(served, tmp_path):
    from playwright.sync_api import sync_playwright

    from .test_ui_browser import ARGS

    _, port, _, _ = served
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, args=ARGS, headless=True
        )
        try:
            page = ctx.new_page()
            page.goto(f"http://{HOST}:{port}/?token={TOKEN}")
            page.get_by_role("button", name="Run inspection").wait_for(timeout=60000)  # the websocket is up
            assert page.url.rstrip("/") == f"http://{HOST}:{port}"  # the token left the address bar
            page.get_by_role("tab", name="Files").click()
            row = (
                "//label[contains(., 'Path on server')]/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input"
            )
            page.locator(f"xpath={row}").fill(str(SAMPLES / "cad" / "featuretype.STL"))
            page.get_by_role("button", name="Open path").click()
            page.get_by_text("Open path is off on this server").first.wait_for(
                timeout=60000
            )  # no data root beyond loopback
        finally:
            ctx.close()


def _post_inspection(api_port) -> str:
    import httpx

    scan, cad = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"
    r = httpx.post(
        f"http://{HOST}:{api_port}/api/inspections",
        headers={"Authorization": f"Bearer {TOKEN}"},
        timeout=60,
        files={"scan": (scan.name, scan.read_bytes()), "cad": (cad.name, cad.read_bytes())},
        data={"tolerance": "0.004"},
    )
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _job(api_port, job_id) -> dict:
    return json.loads(_get(api_port, f"/api/inspections/{job_id}", {"Authorization": f"Bearer {TOKEN}"})[2])


def test_a_killed_worker_fails_its_job_and_the_pool_is_replaced(served):
    proc, _, api_port, _ = served
    first = _post_inspection(api_port)
    _wait(lambda: _job(api_port, first)["status"] == "running", 120, "the job to start")
    workers = [p for p in _children(proc.pid) if "resource_tracker" not in Path(f"/proc/{p}/cmdline").read_text()]
    for pid in workers:
        os.kill(pid, signal.SIGKILL)  # what the OOM killer does
    job = _wait(
        lambda: (lambda j: j if j["status"] in ("done", "failed") else None)(_job(api_port, first)),
        60,
        "the job to end",
    )
    assert job["status"] == "failed" and "worker stopped" in job["error"], job
    health = json.loads(_get(api_port, "/api/health")[2])
    assert health["pool"]["replaced"] >= 1 and health["pool"]["state"] == "ok"
    second = _post_inspection(api_port)
    job = _wait(
        lambda: (lambda j: j if j["status"] in ("done", "failed") else None)(_job(api_port, second)), 240, "a new job"
    )
    assert job["status"] == "done", job


def test_nothing_outlives_a_killed_server_and_a_stopped_one_cleans_up(served):
    proc, _, api_port, tmp = served
    job_id = _post_inspection(api_port)
    _wait(lambda: _job(api_port, job_id)["status"] == "done", 240, "the job")
    assert list((tmp / "tmp").glob("scanqc-ui-*"))
    kids = _children(proc.pid)
    assert kids  # the idle worker and the resource tracker
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    _wait(lambda: not any(_alive(k) for k in kids), 30, "the workers to stop")


def test_a_stopped_server_removes_its_temporary_folder(served):
    proc, port, _, tmp = served
    assert list((tmp / "tmp").glob("scanqc-ui-*"))
    proc.send_signal(signal.SIGTERM)  # at once, as the URLs are printed: the handler is already there
    assert proc.wait(60) == 0
    assert not list((tmp / "tmp").glob("scanqc-ui-*"))


def test_a_server_stopped_while_it_starts_still_cleans_up(tmp_path):
    (tmp_path / "tmp").mkdir()
    exe = Path(sys.executable).with_name("scanqc")
    proc = subprocess.Popen(
        [
            str(exe),
            "serve",
            "--host",
            HOST,
            "--port",
            str(_free_port()),
            "--api-port",
            str(_free_port()),
            "--token",
            TOKEN,
            "--data-dir",
            str(tmp_path / "data"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, TMPDIR=str(tmp_path / "tmp")),
    )
    try:
        _wait(lambda: list((tmp_path / "tmp").glob("scanqc-ui-*")), 120, "the UI's temporary folder")  # mid start-up
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0
        assert not list((tmp_path / "tmp").glob("scanqc-ui-*"))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
