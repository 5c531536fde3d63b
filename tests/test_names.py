"""What the tables call things, on the shipped NIST CTC-01 scan (known answers from the file and the
simulation): feature control frames as the drawing has them, features by type, size and place, sizes
by their limits, and the UI's HTML tables with real cells (nothing from the file unescaped)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from scanqc.app.report import names
from scanqc.app.report.gdt import view_labels
from scanqc.app.ui import gdt_view
from scanqc.registration import InspectConfig, inspect, load_mesh, load_points
from scanqc.registration.inspection.statistics import Tolerance

from .test_cli import scanqc

NIST = Path(__file__).resolve().parents[1] / "samples" / "cad" / "nist_pmi"
SCAN = Path(__file__).resolve().parents[1] / "samples" / "scans" / "nist_ctc_01_scan.ply"


@pytest.fixture(scope="module")
def ctc01():
    cad = load_mesh(NIST / "nist_ctc_01_asme1_ap242.stp")
    cfg = InspectConfig(Tolerance.symmetric(0.1), scan_units="mm")
    return inspect(load_points(SCAN), cad, config=cfg, seed=0)


def test_frames_read_as_the_drawing_has_them(ctc01):
    g = {x["name"]: x for x in ctc01.part.to_dict()["gdt"]}
    assert names.frame_cells(g["position 1"]) == ["⌖", "0.7500", "A", "B", "C"]
    assert names.frame_text(g["profile of surface 2"]) == "⌓ | 0.5000 | A (all around)"  # #27 -> #51: A alone
    assert names.frame_text(g["flatness 1"]) == "⏥ | 0.2000"
    assert names.tolerance_used(g["flatness 1"]) == pytest.approx(100 * g["flatness 1"]["measured"] / 0.2)


def test_a_cylindrical_zone_at_mmc_shows_both_modifiers():
    from scanqc.registration.cad.pmi import GeomTolerance

    pmi = load_mesh(NIST / "nist_ctc_03_asme1_ap242.stp").brep.pmi
    t = next(t for t in pmi.tolerances if t.name == "position 1")
    d = {"kind": t.kind, "tolerance": t.tolerance, "datums": list(t.datums), "zone_diameter": t.diameter_zone}
    assert isinstance(t, GeomTolerance)
    assert names.frame_cells(d | {"material": t.material}) == ["⌖", "⌀1.2700 Ⓜ", "A", "B", "C"]


def test_features_and_sizes_by_what_an_inspector_calls_them(ctc01):
    d = ctc01.part.to_dict()
    named = names.feature_names(d)
    by_face = {fc: f["id"] for f in d["features"] for fc in f["faces"]}
    assert named[by_face[90]] == "hole ⌀35.000 at x -325.0, y -175.0"  # datum B
    assert named[by_face[98]] == "plane z = 0.000 (facing +z)"  # datum A
    assert len(set(named.values())) == len(named)  # two that would read alike are told apart
    sizes = {x["name"]: x for x in d["dimensions"]}
    assert names.size_limits(sizes["diameter 2"]) == pytest.approx((35.0, 35.2))
    assert names.size_used(sizes["diameter 2"]) == float("inf")  # 34.9999 on a side with no tolerance
    assert names.size_used(sizes["diameter 3"]) == pytest.approx(100 * (sizes["diameter 3"]["measured"] - 20) / 0.05)
    assert sorted(t for t, _ in view_labels(ctc01)) == [
        "datum A",
        "datum B · diameter 1 FAIL",
        "datum C · diameter 2 FAIL",
    ]


def test_the_ui_tables_have_real_cells_and_escape_the_file(ctc01):
    from dataclasses import replace

    html = gdt_view.gdt_html(ctc01, "mm")
    assert "<td" in html and "34.8000 to 35.0000" in html and "past its limit" in html
    assert "<b>B</b>: hole ⌀35.000 at x -325.0, y -175.0" in html
    g0 = replace(ctc01.part.gdt[0], name="<script>alert(1)</script>")
    hostile = replace(ctc01, part=replace(ctc01.part, gdt=(g0, *ctc01.part.gdt[1:])))
    assert "<script>" not in gdt_view.gdt_html(hostile, "mm")


def test_the_report_opens_with_every_characteristic_and_ends_signed(tmp_path):
    """The NIST part's report: page 1 states the specification with its unit and one row per characteristic
    (nominal, actual, deviation, tolerance, share used, verdict), each page has the header and 'page k of n',
    notes are whole sentences (not cut), the pose is said in words and datum terms, the sign-off is last."""
    import re
    import subprocess

    out = tmp_path / "out"
    p = scanqc(
        "inspect",
        SCAN,
        NIST / "nist_ctc_01_asme1_ap242.stp",
        "--scan-units",
        "mm",
        "--tolerance",
        "0.1",
        "--part",
        "CTC-01 SN 0042",
        "--out",
        out,
        "-q",
    )
    assert p.returncode == 0, p.stderr
    text = subprocess.run(["pdftotext", "-layout", out / "report.pdf", "-"], capture_output=True, text=True).stdout
    pages = text.split("\f")[:-1]
    n = len(pages)
    assert all(f"page {k} of {n}" in pg and "CTC-01 SN 0042" in pg for k, pg in enumerate(pages, 1))
    first = pages[0]
    assert "within [-0.1, +0.1] mm on at least 99.5% of the scan points" in first
    assert re.search(
        r"position 1 \| 0\.7500 \| A \| B \| C\s+0\s+0\.00\d\d\s+0\.00\d\d\s+0\.7500\s+[01]%\s+PASS", first
    )
    assert re.search(
        r"diameter 2 \(least-squares\)\s+35\.0000\s+34\.9999\s+-0\.0001\s+\+0\.2 / -0\s+past limit\s+FAIL", first
    )
    assert re.search(r"surface deviation .*100\.00%.*PASS", first)  # the surface's own rule holds
    assert "free: rotation about the primary datum, a translation, a translation" in text  # not cut
    assert "in datum terms: the datums A|B|C simulated on the scan lie" in text
    assert "Sign-off" in pages[-1] and "Sign-off" not in "".join(pages[:-1])
    html = (out / "report.html").read_text()
    assert html.index("Characteristics") < html.index("Deviation map") < html.index("Sign-off")
    if os.environ.get("SCANQC_UPDATE_SCREENSHOTS") == "1":  # the README's and the guide's pictures of the report
        docs = Path(__file__).resolve().parents[1] / "docs"
        for k, name in ((1, "report-page-1"), (4, "report-page-map")):
            pdf = out / "report.pdf"
            cmd = ["pdftoppm", "-r", "80", "-png", "-singlefile", "-f", str(k), "-l", str(k), pdf, docs / name]
            subprocess.run(cmd, check=True)
