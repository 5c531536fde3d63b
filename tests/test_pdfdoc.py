"""report.pdf written directly (scanqc.app.report.pdfdoc) and, for text beyond ASCII, by matplotlib: both
read back with poppler (pdftotext, pdftoppm), as a reader would."""

import io
import subprocess

import numpy as np
import pytest
from PIL import Image

from scanqc.app.report.pdf import write_pdf
from scanqc.app.report.pdfdoc import Document, NotAscii, text_width
from scanqc.app.report.table import table


def _png(rgb, size=(40, 20), mode="RGBA"):
    buf = io.BytesIO()
    Image.new(mode, size, rgb + (255,) * (mode == "RGBA")).save(buf, format="PNG")
    return buf.getvalue()


def _pixels(pdf, tmp_path, dpi=36):
    subprocess.run(["pdftoppm", "-r", str(dpi), "-png", "-singlefile", str(pdf), str(tmp_path / "page")], check=True)
    return np.asarray(Image.open(tmp_path / "page.png").convert("RGB"))


def test_text_boxes_images_and_tables_read_back(tmp_path):
    doc = Document()
    p = doc.page()
    p.text(0.1, 0.9, "Inspection (a) \\ b", 12, bold=True)
    p.text(0.1, 0.85, "two\nlines", 9, va="top")
    p.label(0.1, 0.7, "PASS", 20, color=(1, 1, 1), fill=(0.1, 0.56, 0.24), pad=6)
    p.image([0.5, 0.1, 0.4, 0.2], _png((200, 20, 20)))  # wide: fits the rect's width, centred in its height
    p.image([0.1, 0.05, 0.2, 0.2], _png((20, 20, 200), (30, 30), "RGB"))  # RGB: its PNG rows go in as they are
    table(p, 0.1, 0.6, 0.8, [["name", "value"], ["p95", "+0.034"]], 8, {(0, 0): (0.9, 0.9, 0.9)})
    doc.page().text(0.5, 0.5, "second page", 10, ha="center", mono=True)
    doc.write(tmp_path / "t.pdf", title="ScanQC test", creator="ScanQC")
    text = subprocess.run(
        ["pdftotext", "-layout", str(tmp_path / "t.pdf"), "-"], capture_output=True, text=True, check=True
    ).stdout
    for s in ("Inspection (a) \\ b", "two", "lines", "PASS", "name", "+0.034", "second page"):
        assert s in text
    info = subprocess.run(["pdfinfo", str(tmp_path / "t.pdf")], capture_output=True, text=True, check=True).stdout
    assert "Pages:           2" in info and "ScanQC test" in info
    img = _pixels(tmp_path / "t.pdf", tmp_path)  # page 1 at 36 dpi: 298 x 421 pixels
    h, w, _ = img.shape
    red = np.all(np.abs(img.astype(int) - (200, 20, 20)) < 30, axis=2)
    ys, xs = np.nonzero(red)
    assert xs.min() == pytest.approx(0.5 * w, abs=2) and xs.max() == pytest.approx(0.9 * w, abs=2)
    assert (ys.min() + ys.max()) / 2 == pytest.approx(0.8 * h, abs=2)  # centred in the rect's height
    blue = np.all(np.abs(img.astype(int) - (20, 20, 200)) < 30, axis=2)
    ys, xs = np.nonzero(blue)  # a square, as wide as the rect (0.2 of the page) and centred in its height
    assert xs.min() == pytest.approx(0.1 * w, abs=2) and xs.max() == pytest.approx(0.3 * w, abs=2)
    assert (ys.min() + ys.max()) / 2 == pytest.approx(0.85 * h, abs=2)
    green = np.all(np.abs(img.astype(int) - (26, 143, 61)) < 30, axis=2)
    assert green[int(0.28 * h) : int(0.32 * h), int(0.09 * w) : int(0.2 * w)].mean() > 0.3  # the verdict's box


def test_text_beyond_ascii_is_refused_and_the_report_falls_back_to_matplotlib(tmp_path):
    with pytest.raises(NotAscii):
        Document().page().text(0.1, 0.1, "Prüfteil", 10)
    ctx = {
        "part": "Prüfteil 7",
        "scan_file": "scan.ply",
        "cad_file": "teil.stl",
        "date": "2026-12-18",
        "units": "mm",
        "meta": [("Operator", "Jürgen")],
        "version": "0.1",
        "verdict_class": None,
        "verdict_text": "NOT INSPECTED",
        "reason": "alignment to the CAD failed",
        "inspected": False,
    }
    write_pdf(tmp_path / "r.pdf", ctx, b"", b"", b"")
    text = subprocess.run(
        ["pdftotext", str(tmp_path / "r.pdf"), "-"], capture_output=True, text=True, check=True
    ).stdout
    assert "Prüfteil 7" in text and "Jürgen" in text and "NOT INSPECTED" in text
    ctx.update(part="part 7", meta=[("Operator", "J. Smith")])
    write_pdf(tmp_path / "a.pdf", ctx, b"", b"", b"")  # ASCII: written directly
    assert b"/Producer (ScanQC)" in (tmp_path / "a.pdf").read_bytes()
    assert b"/Producer (ScanQC)" not in (tmp_path / "r.pdf").read_bytes()


def test_widths_are_helveticas():
    assert text_width("M", 1000) == 833 and text_width("i", 1000) == 222 and text_width("M", 10, bold=True) == 8.33
    assert text_width("abc", 10, mono=True) == 18.0
