"""The web UI in a real headless Chromium (Debian's, driven by playwright), against a real
`scanqc serve` process: the demo page, upload -> inspect -> heatmap -> tolerance -> callout ->
report download, a two-scan stitch by clicking, two tabs side by side, a 1 M point scan.

Screenshots go to a temporary folder; with SCANQC_UPDATE_SCREENSHOTS=1 they replace docs/ui-*.png.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from .conftest import BUNNY, ROOT, SAMPLES

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
]

pytestmark = [
    pytest.mark.slow,  # a real headless Chromium on software WebGL
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason="Debian chromium is not installed (scripts/setup.sh installs it)"
    ),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Served:
    def __init__(self, *args: str) -> None:
        self.port, self.api_port = _free_port(), _free_port()
        exe = Path(sys.executable).with_name("scanqc")
        self.proc = subprocess.Popen(
            [str(exe), "serve", "--port", str(self.port), "--api-port", str(self.api_port), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        deadline = time.time() + 60
        while time.time() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            if "ScanQC API:" in line:
                return
        self.stop()
        raise RuntimeError("scanqc serve did not start:\n" + "".join(self.lines))

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    if os.environ.get("SCANQC_UPDATE_SCREENSHOTS") == "1":
        return ROOT / "docs"
    return tmp_path_factory.mktemp("shots")


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="scanqc-chromium-")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            args=ARGS,
            headless=True,
            viewport={"width": 1400, "height": 900},
            accept_downloads=True,
        )
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def plain():
    s = Served()
    yield s
    s.stop()


def _open(browser, url: str):
    """A new tab on the UI, once its controls are there."""
    page = browser.new_page()
    page.goto(url)
    page.get_by_role("button", name="Run inspection").wait_for(timeout=30000)
    return page


def _canvas_box(page):
    return page.locator("canvas").first.bounding_box()


def _view(page) -> np.ndarray:
    from PIL import Image

    box = _canvas_box(page)
    img = np.asarray(Image.open(io.BytesIO(page.screenshot(clip=box))).convert("RGB")).astype(int)
    h, w, _ = img.shape
    return img[int(0.3 * h) : int(0.9 * h), int(0.3 * w) : int(0.9 * w)]  # away from notifications and the axes icon


def _scene_ink(page) -> float:
    """Share of the 3D view's pixels that are not background (white)."""
    return float(np.mean(np.abs(_view(page) - 255).sum(axis=2) > 30))


def _heat_share(page) -> float:
    """Share of the 3D view in the heatmap's in-tolerance green (the scan is drawn blue before)."""
    v = _view(page)
    return float(np.mean((v[..., 1] > v[..., 0] + 40) & (v[..., 1] > v[..., 2] + 40)))


def _wait_text(page, text: str, timeout: float = 90.0, *, exact: bool = False):
    page.get_by_text(text, exact=exact).first.wait_for(timeout=timeout * 1000)


def _until(cond, timeout: float, what: str):
    """Wait on the state a test needs (software WebGL draws a new frame when it can), never a fixed time."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return
        time.sleep(0.25)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _upload(page, path: Path) -> None:
    page.get_by_role("tab", name="Files").click()
    with page.expect_file_chooser() as fc:
        page.get_by_role("button", name="Upload scan or CAD").click()
    fc.value.set_files(str(path))
    _wait_text(page, f"{path.name} [")


def _select(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def _fill(page, label: str, text: str) -> None:
    """A text field by the label beside it (viser's text inputs are not tied to their labels)."""
    row = f"//label[contains(., '{label}')]/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input"
    page.locator(f"xpath={row}").fill(text)
    page.locator(f"xpath={row}").press("Enter")


def _set_number(page, label: str, value: float) -> None:
    box = page.get_by_label(label, exact=True)
    box.fill(str(value))
    box.press("Enter")


def test_demo_page_shows_the_part_inspected(browser, shots):
    s = Served("--demo")
    try:
        assert "ScanQC UI:  http://127.0.0.1:" in "".join(s.lines)
        page = browser.new_page()
        page.goto(s.url)
        _wait_text(page, "98.", timeout=120)  # the demo verdict line: "98.xx% of ... points within"
        _until(lambda: _scene_ink(page) > 0.02, 60, "the 3D view to show the part")
        assert page.get_by_text("FAIL").count() >= 1  # the demo part has two bumps and two dents
        page.screenshot(path=str(shots / "ui-demo.png"))
        page.close()
    finally:
        s.stop()


def test_upload_inspect_tolerance_callout_and_report(browser, plain, shots, tmp_path):
    page = _open(browser, plain.url)
    _upload(page, SAMPLES / "cad" / "featuretype.STL")
    _upload(page, SAMPLES / "scans" / "featuretype_scan.ply")
    page.get_by_role(
        "tab", name="Files"
    ).click()  # the point size is said in the file's own length, not a raw slider value
    page.get_by_text(re.compile(r"points drawn [0-9.e+-]+ across \(the file.s own unit: not stated")).first.wait_for(
        timeout=30000
    )
    page.get_by_role("tab", name="Inspect").click()
    _select(page, "Scan", "featuretype_scan.ply")
    _select(page, "CAD", "featuretype.STL")
    _set_number(page, "Tolerance +/-", 0.004)
    _set_number(page, "Colour range +/-", 0.008)
    before = _heat_share(page)
    page.get_by_role("button", name="Run inspection").click()
    _wait_text(page, "points within [-0.004, 0.004]", timeout=120)
    _until(lambda: _heat_share(page) > max(0.02, 5 * before), 60, f"the heatmap (view {before:.3f} green before)")
    assert page.get_by_text("FAIL").count() >= 1
    # a wider band re-judges at once (no re-run): the part passes
    _set_number(page, "Tolerance +/-", 0.05)
    _wait_text(page, "points within [-0.05, 0.05]", timeout=20)
    assert page.get_by_text("PASS").count() >= 1
    _set_number(page, "Tolerance +/-", 0.004)
    _wait_text(page, "points within [-0.004, 0.004]", timeout=20)
    # a callout where the view is centred (the camera frames the part)
    box = _canvas_box(page)
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    _wait_text(page, "Callouts", timeout=20, exact=True)
    _wait_text(page, "#1:", timeout=60)
    page.screenshot(path=str(shots / "ui-inspection.png"))
    page.get_by_role("tab", name="Export").click()
    with page.expect_download(timeout=60000) as dl:
        page.get_by_role("button", name="Download report.html").click()
    html = tmp_path / "report.html"
    dl.value.save_as(html)
    text = html.read_text()
    assert "Callouts" in text and "featuretype_scan.ply" in text and "FAIL" in text.upper()
    with page.expect_download(timeout=60000) as dl:
        page.get_by_role("button", name="Download deviations.csv").click()
    csv = tmp_path / "deviations.csv"
    dl.value.save_as(csv)
    assert csv.read_text().splitlines()[0] == "x,y,z,deviation" and len(csv.read_text().splitlines()) == 52788
    # one callout can be removed
    page.get_by_role("tab", name="Inspect").click()
    page.get_by_role("button", name="Remove callout").click()
    _until(lambda: page.get_by_text("#1:").count() == 0, 30, "the callout to go")
    page.close()


def test_two_scan_stitch_by_clicking_in_a_second_tab(browser, plain, shots):
    """A new tab is a new workspace: stitching there leaves the first tab's work alone."""
    first = _open(browser, plain.url)
    _upload(first, SAMPLES / "cad" / "plate_holes.STL")
    _upload(first, SAMPLES / "cad" / "plate_holes.STL")  # loaded again: said, not silent
    _wait_text(first, "plate_holes.STL is already loaded: this copy is plate_holes.STL (2)", timeout=30)
    page = _open(browser, plain.url)
    _upload(page, BUNNY / "bun000.ply")
    _upload(page, BUNNY / "bun045.ply")
    page.get_by_role("tab", name="Stitch").click()
    _wait_text(page, "No scan ticked", timeout=30)  # an upload is not ticked for stitching by default
    page.get_by_role("button", name="Tick all scans").click()
    _wait_text(page, "Will stitch 2 scans: bun000.ply, bun045.ply", timeout=30)  # the tab says what it takes
    page.get_by_role("button", name="Stitch ticked scans").click()
    _wait_text(page, "2 scans placed", timeout=120)
    _until(lambda: _scene_ink(page) > 0.02, 60, "the stitched scans in the view")
    page.screenshot(path=str(shots / "ui-stitch.png"))
    page.get_by_role("tab", name="Files").click()
    _wait_text(page, "fused-tsdf [mesh]", timeout=60)
    page.get_by_role("tab", name="Export").click()
    with page.expect_download(timeout=60000) as dl:
        page.get_by_role("button", name="Download the fused mesh (PLY)").click()
    assert dl.value.suggested_filename.endswith(".ply")
    # the other tab saw none of it
    first.get_by_role("tab", name="Files").click()
    assert first.get_by_text("bun000.ply [").count() == 0 and first.get_by_text("plate_holes.STL [").count() == 1
    assert first.get_by_text("plate_holes.STL (2) [").count() == 1
    assert page.get_by_text("plate_holes.STL [").count() == 0
    page.close()
    first.close()


def test_upload_past_the_limit_is_refused_with_a_message(browser, tmp_path):
    s = Served("--max-upload-mb", "1")
    try:
        page = _open(browser, s.url)
        page.get_by_role("tab", name="Files").click()
        with page.expect_file_chooser() as fc:
            page.get_by_role("button", name="Upload scan or CAD").click()
        fc.value.set_files(str(BUNNY / "bun000.ply"))  # 1.9 MB
        _wait_text(page, "Upload refused", timeout=30)
        assert page.get_by_text("the limit is 1 MB").count() >= 1
        # and a bad path on the server is a message too, not a crash
        row = "//label[contains(., 'Path on server')]/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input"
        page.locator(f"xpath={row}").fill("/nonexistent/scan.ply")
        page.get_by_role("button", name="Open path").click()
        _wait_text(page, "Open path reads only under", timeout=30)  # outside the data roots: not even whether it exists
        page.locator(f"xpath={row}").fill("nonexistent-scan.ply")
        page.get_by_role("button", name="Open path").click()
        _wait_text(page, "file does not exist", timeout=30)
        page.close()
    finally:
        s.stop()


def test_an_upload_the_api_cannot_take_goes_over_the_websocket_instead(browser, plain):
    """The page cannot reach the API (its port closed here; a proxy in between in real life): after its
    retries the file is handed back to viser's own upload, and it loads all the same."""
    page = _open(browser, plain.url)
    page.wait_for_selector("[data-scanqc-upload]", state="attached")
    page.evaluate(f"document.querySelector('[data-scanqc-upload]').dataset.apiPort = '{_free_port()}'")
    tried = []
    page.on("requestfailed", lambda r: tried.append(r.url) if "/api/ui-uploads/" in r.url else None)
    _upload(page, BUNNY / "bun000.ply")
    assert len(tried) >= 2  # the page tried HTTP first, and again
    assert page.get_by_text("40,256 points").count() >= 1
    page.close()


def test_busy_port_is_refused(plain):
    exe = Path(sys.executable).with_name("scanqc")
    p = subprocess.run(
        [str(exe), "serve", "--port", str(plain.port), "--api-port", str(_free_port())],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "not free" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run(
        [str(exe), "serve", "--port", str(_free_port()), "--api-port", str(_free_port()), "--display-points", "5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "--display-points must be in" in p.stderr and "Traceback" not in p.stderr


def test_the_display_budget_is_the_servers_option(browser):
    s = Served("--display-points", "10000")
    try:
        page = _open(browser, s.url)
        _upload(page, BUNNY / "bun000.ply")
        _wait_text(page, "40,256 points, 10,000 shown")  # the item's line: all its points, those drawn
        page.close()
    finally:
        s.stop()


def test_million_point_scan_shows_a_heatmap_without_freezing(browser, plain, tmp_path):
    """1 M ray-cast points of the featuretype part: upload -> inspection -> heatmap, while the page
    keeps answering (tabs switch, the progress shows)."""
    from scanqc.registration import PointCloud, load_mesh, save_points

    sys.path.insert(0, str(ROOT))
    from bench.synthetic import part_scan

    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    spacing = 0.01
    P, _ = part_scan(cad, np.random.default_rng(1), spacing=spacing, noise=0.0003)
    spacing *= np.sqrt(len(P) / 1.05e6)
    P, _ = part_scan(cad, np.random.default_rng(1), spacing=spacing, noise=0.0003)
    P = P[:1_000_000]
    assert len(P) == 1_000_000
    big = tmp_path / "million.ply"
    save_points(big, PointCloud(P))
    page = _open(browser, plain.url)
    _set_number(page, "Tolerance +/-", 0.004)  # set up first, as for a line's next part: CAD, tolerance
    _upload(page, SAMPLES / "cad" / "featuretype.STL")
    chunks, sent_at = [], []  # the page's upload requests: over HTTP in chunks, not over viser's websocket
    page.on(
        "requestfinished",
        lambda r: (
            (chunks.append(time.perf_counter()), sent_at.append(time.time())) if "/api/ui-uploads/" in r.url else None
        ),
    )
    page.evaluate("""() => { window.__up = new Set();
        new MutationObserver(() => document.querySelectorAll('em').forEach(e => window.__up.add(e.innerText.trim())))
            .observe(document.body, {subtree: true, childList: true, characterData: true}); }""")
    t0 = time.perf_counter()
    _upload(page, big)
    t_loaded = time.perf_counter() - t0
    assert len(chunks) >= big.stat().st_size // (4 << 20), len(chunks)
    assert "uploading" in page.evaluate("Array.from(window.__up)")  # the tab's progress bar said so as chunks came
    t_sent = chunks[-1] - t0
    page.get_by_role("tab", name="Inspect").click()
    # the scan just loaded is the one to inspect, the CAD the only one: nothing to choose
    assert page.get_by_label("Scan", exact=True).input_value() == "million.ply"
    assert page.get_by_label("CAD", exact=True).input_value() == "featuretype.STL"
    # every stage the page shows is recorded as the DOM changes (a poll would miss a short stage)
    page.evaluate("""() => { window.__stages = new Set(); window.__first = {};
        const seen = () => document.querySelectorAll('em').forEach(e => { const x = e.innerText.trim();
            window.__stages.add(x); if (!(x in window.__first)) window.__first[x] = Date.now() / 1000; });
        new MutationObserver(seen).observe(document.body, {subtree: true, childList: true, characterData: true}); }""")
    t_run = time.time()  # (the page's clock and ours: one machine)
    page.get_by_role("button", name="Run inspection").click()
    # while it runs: the page keeps answering (a JS round trip), the server keeps answering (its
    # API, same process), and the progress shows several stages
    import urllib.request

    js, api, heat_seen = [], [], False
    deadline = time.time() + 180
    while time.time() < deadline and not page.get_by_text("points within [-0.004, 0.004]").count():
        t = time.perf_counter()
        page.evaluate("1 + 1")
        js.append(time.perf_counter() - t)
        t = time.perf_counter()
        urllib.request.urlopen(f"http://127.0.0.1:{plain.api_port}/api/health", timeout=30).read()
        api.append(time.perf_counter() - t)
        heat_seen = heat_seen or _heat_share(page) > 0.02  # the map is drawn before the verdict comes
        time.sleep(0.1)
    _wait_text(page, "points within [-0.004, 0.004]", timeout=60)
    t_verdict = time.perf_counter() - t0
    assert heat_seen, "no heatmap was drawn before the verdict"
    _until(lambda: _heat_share(page) > 0.02, 60, "the 1 M-point heatmap")
    first = page.evaluate("window.__first")
    after_upload = first["map drawn, the verdict follows"] - sent_at[-1]  # the page's clock and ours: one machine
    total = after_upload + t_sent
    assert page.get_by_text("1,000,000 points").count() >= 1
    stages = {
        x.split(" (")[0] for x in page.evaluate("Array.from(window.__stages)")
    }  # "aligning (34%)": the stage in plain words
    assert (
        len(
            stages
            & {
                "aligning",
                "preparing",
                "finding the part's pose",
                "refining the pose",
                "fitting to the CAD surface",
                "measuring every point",
            }
        )
        >= 2
    ), stages
    # generous bounds (shared machines): a job on the event loop would stall both for its whole 15-30 s
    assert max(api) < 5.0, f"the server stalled {max(api):.1f} s during the job"
    assert max(js) < 10.0, f"the page stalled {max(js):.1f} s during the job"
    # level of detail: zoomed in, the scan's own points fill the view, in the heatmap's colours
    page.get_by_role("tab", name="Files").click()
    box = _canvas_box(page)
    page.mouse.move(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    for _ in range(12):
        page.mouse.wheel(0, -300)
    _wait_text(page, " in view", timeout=60)
    _until(lambda: _heat_share(page) > 0.02, 30, "the heatmap of the detail")
    print(
        f"\n1 M points: upload {t_sent:.1f} s in {len(chunks)} chunks, upload+load {t_loaded:.1f} s, upload to heatmap "
        f"{total:.1f} s (heatmap {after_upload:.1f} s after the upload's end: Run clicked at "
        f"{t_run - sent_at[-1]:.1f} s, "
        f"the map {first['map drawn, the verdict follows'] - t_run:.1f} s after it; verdict and features "
        f"{t_verdict:.1f} s "
        f"after its start); during the job the slowest "
        f"server reply {max(api):.2f} s, slowest page reply {max(js):.2f} s, stages seen {sorted(stages)}"
    )
    page.close()


def test_align_by_clicking_picked_pairs_and_undo(browser, plain):
    """Auto alignment of two bunny scans, then three point pairs picked on the now coinciding scans
    (the same screen spot on Moving, then on Fixed), alignment from the pairs, and undo of each step."""
    page = _open(browser, plain.url)
    _upload(page, BUNNY / "bun000.ply")
    _upload(page, BUNNY / "bun045.ply")
    page.get_by_role("tab", name="Align").click()
    _select(page, "Moving", "bun045.ply")
    _select(page, "Fixed", "bun000.ply")
    page.get_by_role("button", name="Auto align (global + ICP)").click()
    _wait_text(page, "OK bun045.ply -> bun000.ply", timeout=120)
    import re

    fit = float(re.search(r"fitness (0\.\d+), inlier RMSE", page.content()).group(1))
    assert fit > 0.8  # bun045 overlaps bun000 by about 90 %
    _select(page, "Click action", "pick pair")
    box = _canvas_box(page)
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    spots = [(cx - 40, cy - 20), (cx + 35, cy + 10), (cx, cy + 45)]
    picked = 0
    for x, y in spots:
        page.mouse.click(x, y)  # on Moving
        _wait_text(page, f"{picked} pair(s) picked; next: click on bun000.ply", timeout=60)
        page.mouse.click(x, y)  # the same spot on Fixed
        picked += 1
        _wait_text(page, f"{picked} pair(s) picked; next: click on bun045.ply", timeout=60)
    _wait_text(page, f"{picked} pair(s) picked", timeout=20)
    page.get_by_role("button", name="Align from picked pairs").click()
    _wait_text(page, "from 3 pairs: residual RMS", timeout=20)
    page.get_by_role("button", name="Undo").click()
    _wait_text(page, "Undid one step (1 item(s)); 1 left.", timeout=20)
    page.get_by_role("button", name="Undo").click()
    _wait_text(page, "Undid one step (1 item(s)); 0 left.", timeout=20)
    page.close()


def test_an_inspector_reads_one_current_verdict_regions_and_plain_refusals(browser, shots):
    """The demo as an inspector uses it: the line at the top is the current verdict and follows a new
    tolerance; the worst regions are listed with units and fly the view there; a scan of another part
    says NOT INSPECTED in plain words (no stale numbers); a stitch of every ticked scan leaves the part's
    scan out with its reason and places the bunny scans."""
    s = Served("--demo")
    try:
        page = browser.new_page()
        page.goto(s.url)
        _wait_text(page, "FAIL: featuretype_scan.ply against featuretype.STL", timeout=120)
        assert page.get_by_text("within [-0.004, 0.004] inch").count() >= 1
        _set_number(page, "Tolerance +/-", 0.01)
        _set_number(page, "Pass at % within", 99.0)
        _wait_text(page, "PASS: featuretype_scan.ply against featuretype.STL", timeout=30)  # the share passes it
        _set_number(page, "Fail beyond k x band", 2.0)  # ... with a bump past twice the limit: the limit fails it
        _wait_text(page, "FAIL: featuretype_scan.ply against featuretype.STL", timeout=30)
        _wait_text(page, "beyond 2 times the band (worst +0.02058, limit +0.02)", timeout=30)
        _set_number(page, "Region allowed", 0.5)  # a region up to 0.5 inch across is allowed: the bump is smaller
        _wait_text(page, "PASS: featuretype_scan.ply against featuretype.STL", timeout=30)
        _set_number(page, "Fail beyond k x band", 0.0)
        _set_number(page, "Pass at % within", 99.5)
        _set_number(page, "Tolerance +/-", 0.05)
        _wait_text(page, "within [-0.05, 0.05] inch", timeout=30)  # the top line follows the new band
        _wait_text(page, "PASS: featuretype_scan.ply against featuretype.STL", timeout=30)
        stale = re.compile(r"FAIL: 9\d\.\d+% of \d+ points|\[-0\.004, 0\.004\]")  # the old verdict, the old band
        _until(lambda: page.get_by_text(stale).count() == 0, 30, "no stale verdict or band left on the page")
        _set_number(page, "Tolerance +/-", 0.004)
        _wait_text(page, "FAIL: featuretype_scan.ply against featuretype.STL", timeout=30)
        assert page.get_by_text("deviation (inch)").count() >= 1  # the histogram's axis says the unit
        # the legend floats over the 3-D view: it says what the colours mean, in the part's unit
        legend = page.get_by_text(
            re.compile(
                r"featuretype_scan\.ply, deviation from the CAD in inch: green within the band \[-0\.004, 0\.004\]"
            )
        )
        legend.wait_for(timeout=30000)
        box, canvas = legend.bounding_box(), page.locator("canvas").first.bounding_box()
        assert canvas["x"] <= box["x"] and box["x"] + box["width"] <= canvas["x"] + canvas["width"]  # inside the view
        assert page.get_by_text("Tolerance and colour range in inch (the CAD's unit)").count() == 1
        _set_number(page, "Colour range +/-", 0.002)  # narrower than the band: the map cannot show the band's limits
        _wait_text(page, "up to the colour range [-0.005, 0.005] inch", timeout=30)  # 1.25 x the band, said
        _until(
            lambda: page.get_by_label("Colour range +/-", exact=True).input_value() == "0.005", 30, "the box's range"
        )
        before = _view(page)
        page.get_by_role("tab", name="Files").click()
        page.get_by_role("button", name="View: top").click()  # a standard view
        _until(lambda: np.abs(_view(page).astype(int) - before).mean() > 2.0, 60, "the top view")
        page.get_by_role("tab", name="Inspect").click()
        region = page.get_by_role("button", name=re.compile(r"^R1 (excess|missing) [+-]\d"))
        region.wait_for(timeout=30000)
        assert "inch" in region.inner_text()
        before = _view(page)
        region.click()
        _until(lambda: np.abs(_view(page).astype(int) - before).mean() > 2.0, 60, "the view to fly to the region")
        page.screenshot(path=str(shots / "ui-regions.png"))
        # a scan of another part: NOT INSPECTED, said plainly, and no number of the previous part left
        _select(page, "Scan", "bun000.ply")
        _until(
            lambda: page.get_by_label("Scan units", exact=True).input_value() == "auto", 30, "the units of the new scan"
        )
        _set_number(page, "Tolerance +/-", 0.01)  # typed for the next part: the shown part is not judged again
        _wait_text(page, "Not re-judged", timeout=30)
        assert page.get_by_text("FAIL: featuretype_scan.ply against featuretype.STL").count() == 1
        _select(page, "Scan units", "m")
        page.get_by_role("button", name="Run inspection").click()
        _wait_text(page, "NOT INSPECTED: bun000.ply against featuretype.STL", timeout=120)
        assert page.get_by_text("wrong part, wrong units").count() >= 1
        assert page.get_by_text("within [-0.004, 0.004] inch").count() == 0
        assert page.get_by_role("button", name=re.compile(r"^R1 ")).count() == 0
        # stitch every ticked scan, the part's scan ticked too: it is left out with its reason
        page.get_by_role("tab", name="Files").click()
        page.get_by_label("Include in stitch").first.check()  # the part's scan (the first scan loaded)
        page.get_by_role("tab", name="Stitch").click()
        page.get_by_role("button", name="Stitch ticked scans").click()
        _wait_text(page, "2 scans placed", timeout=180)
        assert page.get_by_text("featuretype_scan.ply: unplaced").count() >= 1
        page.close()
    finally:
        s.stop()


def test_a_step_part_shows_its_gdt_datums_and_the_feature_under_a_callout(browser, plain, shots, tmp_path):
    """One click opens the NIST STEP part with PMI and its shipped scan: the GD&T table shows feature control
    frames and the share of each zone used, the sizes their limits, features and datums by what an inspector
    calls them; the decision rule is changed on the page; a folder opened by path lists its files; a section and
    a callout name the feature they are on."""
    page = _open(browser, plain.url)
    page.get_by_role("tab", name="Files").click()
    _fill(page, "Path on server", str(SAMPLES / "scans"))
    page.get_by_role("button", name="Open path").click()
    _wait_text(page, "scans/: 2 file(s)", timeout=30)  # a plain folder is listed, not read as RGB-D frames
    _select(page, "File in folder", "featuretype_scan.ply")
    _wait_text(page, "featuretype_scan.ply [", timeout=60)
    page.get_by_role("button", name="Remove", exact=True).first.click()  # (it would share the views below)
    _until(lambda: page.get_by_text("featuretype_scan.ply [").count() == 0, 30, "the picked file removed")
    page.get_by_role("button", name="Open the GD&T sample (NIST CTC-01)").click()
    page.get_by_role("tab", name="Inspect").click()
    _wait_text(page, "decision rule: simple", timeout=180)
    assert page.get_by_text("flatness 1").count() >= 1 and page.get_by_text("position 1").count() >= 1
    assert page.get_by_text("⌖", exact=True).count() == 2  # each position item's frame: symbol, zone, datums
    assert page.get_by_text("34.8000 to 35.0000", exact=True).count() == 1  # datum B's limits (35 -0.2/+0)
    assert page.get_by_text("(all around)").count() == 0 and page.get_by_text("all around", exact=True).count() == 1
    _wait_text(page, "hole ⌀35.000 at x -325.0, y -175.0")  # datum B by its type, size and place
    assert page.get_by_text(re.compile(r"\bF\d+\b")).count() == 0  # no internal feature id in the tables
    assert page.get_by_text("FAIL", exact=True).count() >= 2  # datums B and C, both sizes fail
    _select(page, "Decision rule", "iso14253")
    _wait_text(page, "decision rule: iso14253", timeout=30)
    _wait_text(page, "NOT PROVEN", timeout=30)  # datum C at 34.9999 on its 35.0 limit: U straddles it
    _select(page, "Decision rule", "simple")
    _wait_text(page, "decision rule: simple", timeout=30)
    page.get_by_text("decision rule: simple").first.scroll_into_view_if_needed()
    page.screenshot(path=str(shots / "ui-gdt.png"))
    row = "//label[contains(., 'Section plane')]/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input"
    page.locator(f"xpath={row}").fill("z=-25")  # a section: its figure and outline in the view, and into the report
    page.locator(f"xpath={row}").press("Enter")
    page.get_by_role("button", name="Add section").click()
    page.get_by_text(re.compile(r"Section z=-25: [0-9,]+ points, deviation [+-]")).first.wait_for(timeout=60000)
    _wait_text(page, "(1 in the report)")
    before = _view(page)
    page.get_by_role("tab", name="Files").click()
    page.get_by_role("button", name="View: top").click()  # the whole part from above: its centre is the top face
    _until(lambda: np.abs(_view(page).astype(int) - before).mean() > 2.0, 60, "the top view")
    box = _canvas_box(page)
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.get_by_role("tab", name="Inspect").click()
    page.get_by_text(re.compile(r"#1: \(.*\) [+-][0-9.e-]+ on (plane|hole|cylinder).* \(F\d+")).first.wait_for(
        timeout=30000
    )
    magenta = lambda img: int(np.sum((img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] > 150)))  # noqa: E731
    try:
        _until(lambda: magenta(_view(page)) > 200, 60, "the clicked feature highlighted in the view")
    finally:
        page.screenshot(path="/tmp/x/sel.png")
    page.close()


def test_a_zip_of_rgbd_frames_becomes_a_coloured_mesh(browser, plain, tmp_path):
    """The Redwood frames zipped and uploaded: the RGB-D job runs and its fused mesh joins the scene."""
    import zipfile

    from .test_rgbd import REDWOOD

    z = tmp_path / "livingroom.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in sorted(REDWOOD.rglob("*")):
            if p.is_file():
                zf.write(p, "livingroom/" + p.relative_to(REDWOOD).as_posix())
    page = _open(browser, plain.url)
    page.get_by_role("tab", name="Files").click()
    with page.expect_file_chooser() as fc:
        page.get_by_role("button", name="Upload scan or CAD").click()
    fc.value.set_files(str(z))
    _wait_text(page, "5 of 5 frames placed", timeout=180)
    _wait_text(page, "livingroom-fused [")
    page.close()


def test_production_tab_saves_a_plan_runs_it_and_shows_the_trend(browser, shots, tmp_path):
    """Each part keeps its own identity: the plan holds no serial or colour range, a run shows its part on the
    top line and the map (not the part before), and choosing another scan clears the last part's serial."""
    s = Served("--demo", "--data-dir", str(tmp_path / "data"))
    try:
        page = browser.new_page()
        page.goto(s.url)
        _wait_text(page, "98.", timeout=120)  # the demo part is inspected
        page.get_by_role("tab", name="Inspect").click()
        page.get_by_text("Report details").click()
        _fill(page, "Part / serial", "SN-0")
        page.get_by_role("tab", name="Production").click()
        _fill(page, "Plan name", "demo line")
        page.get_by_role("button", name="Save as plan").click()
        _wait_text(page, "Plan saved", timeout=60)
        plan = json.loads((tmp_path / "data" / "ui-production" / "plans" / "demo_line" / "plan.json").read_text())
        assert "part" not in plan["options"] and "range" not in plan["options"]
        for n in (1, 2):
            page.get_by_role("tab", name="Inspect").click()
            _fill(page, "Part / serial", f"SN-{n}")
            page.get_by_role("tab", name="Production").click()
            page.get_by_role("button", name="Run plan on the scan").click()
            _wait_text(page, f"{n} parts", timeout=180)
            _wait_text(page, f"part SN-{n} (featuretype_scan.ply)")  # the top line names the part it shows
        assert page.get_by_text(re.compile(r"part SN-1 \(")).count() == 0  # the top line is not the last part's
        # trends: out of specification said first, by serial (the share within the band is under its 99.5 %)
        _wait_text(page, "within tolerance % out of specification on SN-1, SN-2", timeout=30)
        _wait_text(page, "part (serial)", timeout=30)  # the chart's x axis is the parts' serials
        page.get_by_text("part (serial)").first.scroll_into_view_if_needed()
        page.screenshot(path=str(shots / "ui-trends.png"))
        assert (tmp_path / "data" / "ui-production" / "results" / "results.sqlite").is_file()
        page.get_by_role("tab", name="Inspect").click()
        _select(page, "Scan", "bun000.ply")  # another scan is another part
        row = "//label[contains(., 'Part / serial')]/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input"
        _until(lambda: page.locator(f"xpath={row}").input_value() == "", 30, "the last part's serial cleared")
        page.close()
    finally:
        s.stop()


def _grey_share(page) -> float:
    v = _view(page)
    return float(np.mean(np.abs(v - 170).max(axis=2) < 12))


def test_compare_tab_finds_a_bump_labels_it_and_shows_only_significant_change(browser, plain, shots, tmp_path):
    """Two epochs of the bunny (bun.conf), a 2 mm bump in one: M3C2 from the Compare tab finds it, labels the
    region with its height, the legend states the level of detection; far-apart epochs are refused in words."""
    from scanqc.registration import PointCloud, load_points, save_points
    from scanqc.registration.transforms import apply, read_stanford_conf

    from .test_compare import _bumped

    conf = read_stanford_conf(str(BUNNY / "bun.conf"))
    A, B = (apply(conf[f"{n}.ply"], load_points(BUNNY / f"{n}.ply").points) for n in ("bun000", "bun045"))
    B2, _, _ = _bumped(B, A)
    for name, P in (("epoch1.ply", A), ("epoch2.ply", B2), ("elsewhere.ply", B + [2.0, 0, 0])):
        save_points(tmp_path / name, PointCloud(P))
    page = _open(browser, plain.url)
    for name in ("epoch1.ply", "epoch2.ply", "elsewhere.ply"):
        _upload(page, tmp_path / name)
    page.get_by_role("tab", name="Compare").click()
    _select(page, "Reference", "epoch1.ply")
    _select(page, "Compared", "epoch2.ply")
    page.get_by_role("button", name="Run comparison").click()
    _wait_text(page, "Significant change:", timeout=120)
    _wait_text(page, "Level of detection (LoD95): median", timeout=30)
    _wait_text(page, "(from the data)", timeout=30)
    page.get_by_role("button", name=re.compile(r"^R1: \+0\.00(19|20)")).wait_for(timeout=30000)  # the bump, 2 mm
    _until(lambda: _scene_ink(page) > 0.02, 60, "the comparison drawn")
    page.screenshot(path=str(shots / "ui-compare.png"))
    before = _grey_share(page)
    page.get_by_label("Only significant", exact=True).check()
    _until(lambda: _grey_share(page) > before + 0.01, 60, "the insignificant change greyed")
    _select(page, "Compared", "elsewhere.ply")
    page.get_by_role("button", name="Run comparison").click()
    _wait_text(page, "NOT COMPARED", timeout=120)
    _wait_text(page, "The two epochs do not overlap", timeout=30)
    page.close()


def test_a_zip_of_lidar_frames_becomes_a_map_with_its_trajectory(browser, plain, shots, tmp_path):
    """A zip of LiDAR frames uploaded in Files: the odometry runs, its map becomes an item and its
    trajectory a line over it."""
    import zipfile

    pytest.importorskip("open3d")
    from bench.simulate_lidar import simulate

    simulate(tmp_path / "seq", frames=500, beams=32, columns=512, first=25)
    with zipfile.ZipFile(tmp_path / "drive.zip", "w") as z:
        for f in sorted((tmp_path / "seq" / "frames").iterdir()):
            z.write(f, f"drive/{f.name}")
    page = _open(browser, plain.url)
    page.get_by_role("tab", name="Files").click()
    with page.expect_file_chooser() as fc:
        page.get_by_role("button", name="Upload scan or CAD").click()
    fc.value.set_files(str(tmp_path / "drive.zip"))
    _wait_text(page, "25 frames registered", timeout=180)
    _wait_text(page, "drive-map [", timeout=60)
    _until(lambda: _scene_ink(page) > 0.01, 60, "the map and its trajectory in the view")
    red = lambda: float(np.mean((_view(page)[..., 0] > 180) & (_view(page)[..., 1] < 90)))  # noqa: E731
    _until(lambda: red() > 0.0005, 60, "the trajectory's red line")
    page.screenshot(path=str(shots / "ui-odometry.png"))
    page.close()
