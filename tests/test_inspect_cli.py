"""`scanqc inspect` end to end: the JSON contract, every output file, the reports' content, and
a cross-check of the deviations against CloudCompare's cloud-to-mesh distance."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from scanqc.registration import Mesh, load, load_mesh

from .conftest import BUNNY, SAMPLES
from .test_cli import scanqc

STATS = {"n", "mean", "std", "rms", "min", "max", "p05", "p50", "p95", "within_tolerance_pct"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One real inspection of a bunny scan against the decimated zippered mesh, with all outputs."""
    out = tmp_path_factory.mktemp("inspect")
    p = scanqc(
        "inspect",
        BUNNY / "bun045.ply",
        BUNNY / "reconstruction" / "bun_zipper_res2.ply",
        "--tolerance",
        "0.0005",
        "--scan-units",
        "m",
        "--cad-units",
        "m",
        "--out",
        out,
        "--json",
        "-q",
    )
    return p, out


def test_json_contract_and_exit_code(run):
    p, out = run
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert p.stdout.count("\n") == 1
    assert d["status"] == "ok" and d["verdict"] in ("pass", "fail")
    assert np.asarray(d["T_cad_scan"]).shape == (4, 4)
    assert STATS <= set(d["stats"])
    assert "deviation_s" in d["timings"]
    assert set(d["files"]) == {"csv", "ply", "summary", "html", "pdf"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stats"] == d["stats"] and summary["verdict"] == d["verdict"]
    assert summary["config"]["tolerance"] == {"upper": 0.0005, "lower": -0.0005}


def test_csv_is_in_input_order_in_the_cad_frame(run):
    p, out = run
    d = json.loads(p.stdout)
    lines = (out / "deviations.csv").read_text().splitlines()
    assert lines[0] == "x,y,z,deviation"
    data = np.loadtxt(out / "deviations.csv", delimiter=",", skiprows=1)
    src = load(BUNNY / "bun045.ply").points
    assert len(data) == len(src)
    T = np.asarray(d["T_cad_scan"])
    np.testing.assert_allclose(data[:, :3], src @ T[:3, :3].T + T[:3, 3], atol=1e-8)
    assert np.mean(data[:, 3]) == pytest.approx(d["stats"]["mean"], abs=1e-9)


def test_ply_holds_colors_and_the_deviation_scalar(run):
    p, out = run
    cloud = load(out / "deviation.ply")
    assert cloud.colors is not None and len(cloud) == 40097
    head = (out / "deviation.ply").read_bytes()[:600].decode("ascii", "replace")
    assert "property float deviation" in head and "property uchar sign_uncertain" in head
    # the bunny in metres at +/-0.5 mm: float keeps x y z within a thousandth of the tolerance
    assert "property float x" in head
    src, d = load(BUNNY / "bun045.ply").points, json.loads(p.stdout)
    T = np.asarray(d["T_cad_scan"])
    assert np.abs(cloud.points - (src @ T[:3, :3].T + T[:3, 3])).max() <= 1e-3 * 0.0005


def test_csv_and_ply_written_in_blocks_are_the_files_of_one_block(tmp_path, monkeypatch, rng):
    """deviations.csv and deviation.ply are packed a block at a time (bounded buffers): blocks of 1,000
    rows give the bytes of one block, and every CSV row of a column has the same decimals (the whole
    column's, not each block's: a block of small values once printed more digits than the rest)."""
    import scanqc.app.report.writers as W
    from scanqc.registration.inspection.statistics import Tolerance

    P = np.vstack([rng.uniform(-0.5, 0.5, (2500, 3)), rng.uniform(-80.0, 80.0, (2500, 3))])  # block 1's values small
    dev, unc, tol = rng.normal(0, 0.01, 5000), rng.random(5000) < 0.1, Tolerance.symmetric(0.02)
    W.write_csv(tmp_path / "one.csv", P, dev)
    W.write_ply(tmp_path / "one.ply", P, dev, unc, tol)
    monkeypatch.setattr(W, "BLOCK", 1000)
    W.write_csv(tmp_path / "blocks.csv", P, dev)
    W.write_ply(tmp_path / "blocks.ply", P, dev, unc, tol)
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "blocks.csv").read_bytes()
    assert (tmp_path / "one.ply").read_bytes() == (tmp_path / "blocks.ply").read_bytes()
    rows = (tmp_path / "blocks.csv").read_text().splitlines()[1:]
    assert len(rows) == 5000 and len({tuple(len(v.split(".")[-1]) for v in r.split(",")) for r in rows}) == 1
    np.testing.assert_allclose(
        np.loadtxt(tmp_path / "blocks.csv", delimiter=",", skiprows=1), np.c_[P, dev], rtol=1e-8, atol=1e-7
    )
    cloud = load(tmp_path / "blocks.ply")
    assert "property float x" in (tmp_path / "blocks.ply").read_bytes()[:400].decode("latin-1")
    assert np.abs(cloud.points - P).max() <= 1e-3 * 0.02  # float, within a thousandth of the tolerance
    W.write_ply(tmp_path / "tight.ply", P, dev, unc, Tolerance.symmetric(1e-6))  # too tight for float at 80: double
    assert "property double x" in (tmp_path / "tight.ply").read_bytes()[:400].decode("latin-1")
    np.testing.assert_array_equal(load(tmp_path / "tight.ply").points, P)
    P[4321, 1] = np.nan  # a value that is not a number is refused, not written as digits
    with pytest.raises(ValueError, match="finite"):
        W.write_csv(tmp_path / "nan.csv", P, dev)


def test_html_is_self_contained_with_figures_and_tables(run):
    _, out = run
    html = (out / "report.html").read_text()
    assert len(re.findall(r'<img [^>]*src="data:image/png;base64,', html)) == 3  # large map, four views, histogram
    assert not re.search(r'(src|href)="(https?:)?//', html), "no external links"
    for needle in ("Verdict", "T_cad_scan", "Statistics", "Worst regions", "within %", "Sign-off", "bun_zipper_res2"):
        assert needle in html
    assert "not closed" in html  # the CAD's holes are reported


def test_pdf_has_its_pages_text_and_renders(run, tmp_path):
    """Poppler (Debian poppler-utils, installed by scripts/setup.sh) reads the text and renders the pages."""
    _, out = run
    pdf = (out / "report.pdf").read_bytes()
    assert (
        pdf.startswith(b"%PDF") and len(re.findall(rb"/Type\s*/Page[^s]", pdf)) == 6
    )  # summary, conditions and alignment, large map, four views, histogram + regions, sign-off
    text = subprocess.run(
        ["pdftotext", "-layout", str(out / "report.pdf"), "-"], capture_output=True, text=True, check=True
    ).stdout
    for needle in (
        "Inspection report",
        "Alignment",
        "T_cad_scan",
        "Statistics",
        "Deviation map",
        "Histogram",
        "Worst regions",
        "Inspector",
        "within %",
        "Specification",
        "Characteristics",
        "Measurement conditions",
        "page 1 of 6",
        "page 6 of 6",
    ):
        assert needle in text, needle
    assert text.index("Characteristics") < text.index("Deviation map") < text.index("Sign-off")  # summary first
    subprocess.run(["pdftoppm", "-r", "30", "-png", str(out / "report.pdf"), str(tmp_path / "pg")], check=True)
    pages = sorted(tmp_path.glob("pg*.png"))
    assert len(pages) == 6 and all(pg.stat().st_size > 3000 for pg in pages)


def test_mismatched_units_exit_2_with_hint(tmp_path):
    stl = load_mesh(SAMPLES / "cad" / "featuretype.STL")  # inches
    scan = tmp_path / "scan_mm.xyz"
    np.savetxt(scan, stl.sample_points(0.02, seed=0).points * 25.4)  # written in mm, not said
    p = scanqc("inspect", scan, SAMPLES / "cad" / "featuretype.STL", "--tolerance", "0.004", "--json", "-q")
    assert p.returncode == 2 and p.stdout == "" and "Traceback" not in p.stderr
    assert "units mismatch" in p.stderr and "--scan-units" in p.stderr


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["--tolerance", "-1"],
        ["--tolerance", "0.1", "--upper", "0.2"],
        ["--tolerance", "0.1", "--pass-pct", "120"],
        ["--tolerance", "0.1", "--scan-units", "furlong"],
    ],
)
def test_bad_options_exit_2(args):
    p = scanqc("inspect", BUNNY / "bun045.ply", BUNNY / "reconstruction" / "bun_zipper_res2.ply", "--json", "-q", *args)
    assert p.returncode == 2 and p.stdout == "" and "Traceback" not in p.stderr and p.stderr.strip()


def test_empty_scan_and_point_cloud_as_cad_exit_2(tmp_path):
    empty = tmp_path / "empty.xyz"
    empty.write_text("# nothing\n")
    p = scanqc("inspect", empty, SAMPLES / "cad" / "plate_holes.STL", "--tolerance", "0.1", "-q")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    p = scanqc("inspect", BUNNY / "bun045.ply", BUNNY / "bun000.ply", "--tolerance", "0.1", "-q")
    assert p.returncode == 2 and "not a triangle mesh" in p.stderr


def test_non_overlapping_scan_fails_exit_1(tmp_path):
    """A scan of the plate against the featuretype block (both in mm): no verdict, exit 1."""
    from bench.synthetic import raycast_scan

    plate = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
    P, _ = raycast_scan(plate, directions=[(0.3, 0.2, -1.0)], spacing=2.0)
    scan = tmp_path / "plate.npy"
    np.save(scan, P)
    block = tmp_path / "block_mm.stl"
    import trimesh

    ft = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    trimesh.Trimesh(ft.vertices * 25.4, ft.faces).export(str(block))
    p = scanqc("inspect", scan, block, "--tolerance", "0.1", "--scan-units", "mm", "--cad-units", "mm", "--json", "-q")
    assert p.returncode == 1
    d = json.loads(p.stdout)
    assert d["status"] == "failed" and d["verdict"] is None and d["reason"]


@pytest.mark.skipif(
    shutil.which("CloudCompare") is None, reason="Debian package cloudcompare not installed (.ci/run installs it)"
)
def test_deviations_agree_with_cloudcompare(tmp_path):
    """Independent cross-check: CloudCompare's C2M signed distances on the same points and mesh."""
    from bench.deviation import cloudcompare, make_scan
    from scanqc.registration.inspection.deviation import Surface

    raw = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    cad = Mesh(raw.vertices * 25.4, raw.faces)
    P = make_scan(cad, 20000)
    ours = Surface(cad).signed_distance(P).signed
    cc, _, _ = cloudcompare(P, cad, tmp_path)
    diff = np.abs(ours - cc)
    assert np.median(diff) < 0.002 * 0.01 and np.percentile(diff, 99) < 0.002
    assert np.mean(np.sign(ours) == np.sign(cc)) > 0.999


def test_inspect_batch_reports_each_scan_and_goes_on(tmp_path):
    import json as _json

    scan = SAMPLES / "scans" / "featuretype_scan.ply"
    p = scanqc(
        "inspect-batch",
        SAMPLES / "cad" / "featuretype.STL",
        scan,
        tmp_path / "missing.ply",
        scan,
        "--tolerance",
        "0.004",
        "--out",
        tmp_path / "out",
        "--json",
        "-q",
    )
    assert p.returncode == 1, p.stderr
    d = _json.loads(p.stdout)
    assert [r["status"] for r in d["results"]] == ["ok", "bad_input", "ok"]
    assert d["counts"] == {"pass": 0, "fail": 2, "not_inspected": 1}
    assert sorted(x.name for x in (tmp_path / "out").iterdir()) == ["featuretype_scan", "featuretype_scan-2"]
    assert (tmp_path / "out" / "featuretype_scan-2" / "report.pdf").stat().st_size > 10_000


def test_a_failed_inspection_gets_a_not_inspected_report_with_nothing_to_sign(tmp_path):
    """A scan of another part: exit 1, and the report says NOT INSPECTED with the reason: no statistics,
    map, regions or sign-off, no deviations.csv or deviation.ply."""
    out = tmp_path / "out"
    p = scanqc(
        "inspect",
        BUNNY / "bun000.ply",
        SAMPLES / "cad" / "featuretype.STL",
        "--tolerance",
        "0.004",
        "--scan-units",
        "m",
        "--cad-units",
        "inch",
        "--out",
        out,
        "--json",
        "-q",
    )
    assert p.returncode == 1, p.stderr
    assert sorted(f.name for f in out.iterdir()) == ["report.html", "report.pdf", "summary.json"]
    html = (out / "report.html").read_text()
    assert (
        "NOT INSPECTED" in html and "Sign-off" not in html and "Statistics" not in html and "Worst regions" not in html
    )
    text = subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], capture_output=True, text=True).stdout
    assert "NOT INSPECTED" in text and "Signature" not in text and "Statistics" not in text
    assert (
        subprocess.run(["pdfinfo", str(out / "report.pdf")], capture_output=True, text=True).stdout.count("Pages:") == 1
    )


def test_the_report_carries_the_measurement_fields_units_and_region_labels(tmp_path):
    out = tmp_path / "out"
    p = scanqc(
        "inspect",
        SAMPLES / "scans" / "featuretype_scan.ply",
        SAMPLES / "cad" / "featuretype.STL",
        "--tolerance",
        "0.004",
        "--scan-units",
        "inch",
        "--cad-units",
        "inch",
        "--out",
        out,
        "--json",
        "-q",
        "--part",
        "FT-1042 SN 0007",
        "--operator",
        "A. Inspector",
        "--instrument",
        "Scanner X",
        "--drawing-revision",
        "C",
    )
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["report"] == {
        "part": "FT-1042 SN 0007",
        "operator": "A. Inspector",
        "instrument": "Scanner X",
        "drawing_revision": "C",
    }
    html = (out / "report.html").read_text()
    for text in (
        "FT-1042 SN 0007",
        "A. Inspector",
        "Scanner X",
        "Drawing revision",
        "max deviation (inch)",
        "<td>R1</td>",
        "Deviation map (inch)",
    ):
        assert text in html, text
    pdf = subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], capture_output=True, text=True).stdout
    assert "FT-1042 SN 0007" in pdf and "max dev (inch)" in pdf and "R1" in pdf and "Deviation map (isometric)" in pdf


def test_no_csv_and_no_features_leave_those_outputs_out(tmp_path):
    """Switches that are on by default turn off with --no-X (deviations.csv of 10 M rows is optional;
    the deviations stay in deviation.ply)."""
    p = scanqc(
        "inspect",
        SAMPLES / "scans" / "featuretype_scan.ply",
        SAMPLES / "cad" / "featuretype.STEP",
        "--tolerance",
        "0.1",
        "--out",
        tmp_path,
        "--no-csv",
        "--no-features",
        "--json",
        "-q",
    )
    assert p.returncode in (0, 1), p.stderr
    d = json.loads(p.stdout)
    assert not (tmp_path / "deviations.csv").exists() and "csv" not in d["files"]
    assert (tmp_path / "deviation.ply").exists() and d["features"] == []
    assert len(load(tmp_path / "deviation.ply").points) == d["stats"]["n"]
