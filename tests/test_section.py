"""Sections: parsing, the nominal outline of a known solid, the cut of a scan, the CLI's files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration.errors import ParameterError
from scanqc.registration.geometry import Mesh
from scanqc.registration.inspection.section import cut, outline, section_plane

ROOT = Path(__file__).resolve().parents[1]


def _box(size=(2.0, 1.0, 1.0)):
    import trimesh

    b = trimesh.creation.box(extents=size)
    return Mesh(np.asarray(b.vertices, float), np.asarray(b.faces), "box")


@pytest.mark.parametrize(
    "spec,point,normal",
    [
        ("z=0.25", [0, 0, 0.25], [0, 0, 1]),
        ("X = -1e-1", [-0.1, 0, 0], [1, 0, 0]),
        ("0,0,0,0,3,4", [0, 0, 0], [0, 0.6, 0.8]),
    ],
)
def test_section_specs(spec, point, normal):
    p = section_plane(spec)
    assert np.allclose(p.point, point) and np.allclose(p.normal, normal)


@pytest.mark.parametrize("spec", ["", "w=1", "z=", "1,2,3", "0,0,0,0,0,0", "0,0,0,nan,0,1", "z=abc"])
def test_bad_section_specs_are_refused(spec):
    with pytest.raises(ParameterError, match="section"):
        section_plane(spec)


def test_outline_of_a_box_is_its_perimeter():
    m = _box()
    seg = outline(m.vertices, m.faces, np.array([0, 0, 0.1]), np.array([0, 0, 1.0]))
    assert np.sum(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)) == pytest.approx(6.0)  # 2 * (2 + 1)
    assert np.allclose(seg[:, :, 2], 0.1)
    assert len(outline(m.vertices, m.faces, np.array([0, 0, 5.0]), np.array([0, 0, 1.0]))) == 0


def test_cut_keeps_the_slab_and_its_deviations():
    m = _box()
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.5, 0.5, (5000, 3))
    dev = X[:, 0].copy()
    c = cut(section_plane("z=0"), X, dev, X * 0.9, m, thickness=0.1)
    assert np.all(np.abs(X[c.index, 2]) <= 0.05) and 300 < len(c.index) < 700
    assert np.allclose(c.deviations, X[c.index, 0]) and np.allclose(c.points_uv[:, 0], X[c.index, 0])
    assert c.to_dict()["n_points"] == len(c.index) and c.to_dict()["note"] == ""


def test_cli_writes_one_csv_per_section_and_refuses_a_bad_one(tmp_path):
    scan, cad = ROOT / "samples" / "scans" / "featuretype_scan.ply", ROOT / "samples" / "cad" / "featuretype.STL"
    cli = (
        [str(ROOT / ".venv" / "bin" / "scanqc")]
        if (ROOT / ".venv" / "bin" / "scanqc").exists()
        else [sys.executable, "-m", "scanqc.app.cli"]
    )
    out = tmp_path / "out"
    out.mkdir()
    run = subprocess.run(
        [
            *cli,
            "inspect",
            str(scan),
            str(cad),
            "--tolerance",
            "0.01",
            "--section",
            "z=0.5",
            "--section",
            "x=2.5",
            "--out",
            str(out),
            "-q",
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    lines = (out / "section_1.csv").read_text().splitlines()
    assert lines[1] == "u,v,x,y,z,deviation,closest_u,closest_v" and len(lines) > 20
    assert (out / "section_2.csv").exists() and "Section z=0.5" in (out / "report.html").read_text()
    bad = subprocess.run(
        [*cli, "inspect", str(scan), str(cad), "--tolerance", "0.01", "--section", "q=1"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "section" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
