"""`inspect --flexible`: a plate bent in its free state, with a dent. The issue's case: 200 x 100 x 3 mm,
scanned on its top face, bent 1 mm along its length, a 0.3 mm dent of 4 mm radius."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanqc.registration import InspectConfig, Mesh, PointCloud, inspect, save_points
from scanqc.registration.inspection.statistics import Tolerance

from .test_cli import scanqc

DENT = (70.0, 40.0)


@pytest.fixture(scope="module")
def plate():
    import trimesh

    box = trimesh.creation.box(extents=(200, 100, 3))
    box.apply_translation((100, 50, 1.5))
    return Mesh(np.asarray(box.vertices, float), np.asarray(box.faces, np.int64), "plate", None, "mm")


@pytest.fixture(scope="module")
def bent_scan():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 200, 80_000), rng.uniform(0, 100, 80_000)
    bend = 4.0 * (x / 200) * (1 - x / 200)  # 1 mm at the middle
    r = np.hypot(x - DENT[0], y - DENT[1])
    dent = np.where(r < 4, -0.3 * (1 + np.cos(np.pi * r / 4)) / 2, 0.0)
    return np.c_[x, y, 3.0 + bend + dent + rng.normal(0, 0.005, len(x))]


def _figures(res):
    d, X = res.deviations, res.points_cad
    r = np.hypot(X[:, 0] - DENT[0], X[:, 1] - DENT[1])
    return d[r < 1].min(), float(np.percentile(np.abs(d[r > 12]), 95))


@pytest.mark.slow
def test_flexible_takes_the_bend_out_and_keeps_the_dent(plate, bent_scan):
    cfg = dict(tolerance=Tolerance.symmetric(0.05), scan_units="mm")
    rigid = inspect(bent_scan, plate, config=InspectConfig(**cfg), T_init=np.eye(4))
    flex = inspect(bent_scan, plate, config=InspectConfig(**cfg, flexible=True), T_init=np.eye(4))
    dent_r, far_r = _figures(rigid)
    dent_f, far_f = _figures(flex)
    print(f"\nplate: rigid dent {dent_r:.4f}, far p95 {far_r:.4f}; flexible dent {dent_f:.4f}, far p95 {far_f:.4f}")
    assert far_r > 0.2  # without it the bend dominates
    assert abs(dent_f + 0.3) <= 0.10 * 0.3 and far_f <= 0.03, (dent_f, far_f)
    f = flex.to_dict()["flexible"]
    assert 0.5 < f["max"] < 1.0 and f["stiffness_length"] == pytest.approx(0.1 * np.linalg.norm([200, 100, 3]))
    assert flex.flexible.deformation.shape == (len(bent_scan),) and "flexible: bending up to" in flex.reason
    assert rigid.to_dict()["flexible"] is None


@pytest.mark.slow
@pytest.mark.parametrize(
    "centre, radius", [((100.0, 50.0), 8.0), ((60.0, 50.0), 10.0), ((3.0, 3.0), 4.0), ((195.0, 50.0), 4.0)]
)
def test_a_dent_narrower_than_the_stiffness_keeps_its_depth_wherever_it_sits(plate, centre, radius):
    """Mid-plate, wide (20 mm across against the 22.4 mm stiffness length), in a corner, at an edge: the dent
    reads within 10 % of its 0.3 mm (the kernel lets go of it once the bend is out: its floor is the residuals'
    own spread, not the rigid fit's RMS, which holds the bend)."""
    rng = np.random.default_rng(5)
    x, y = rng.uniform(0, 200, 80_000), rng.uniform(0, 100, 80_000)
    r = np.hypot(x - centre[0], y - centre[1])
    dent = np.where(r < radius, -0.3 * (1 + np.cos(np.pi * r / radius)) / 2, 0.0)
    P = np.c_[x, y, 3.0 + 4.0 * (x / 200) * (1 - x / 200) + dent + rng.normal(0, 0.005, len(x))]
    cfg = InspectConfig(tolerance=Tolerance.symmetric(0.05), scan_units="mm", flexible=True)
    res = inspect(P, plate, config=cfg, T_init=np.eye(4))
    X, d = res.points_cad, res.deviations
    rr = np.hypot(X[:, 0] - centre[0], X[:, 1] - centre[1])
    deepest = -0.3 * (1 + np.cos(np.pi * rr[rr < 1].min() / radius)) / 2  # the true depth at the nearest point
    assert abs(d[rr < 1].min() - deepest) <= 0.10 * 0.3, (d[rr < 1].min(), deepest)
    assert np.percentile(np.abs(d[rr > radius + 10]), 95) <= 0.03


def test_cli_flexible_writes_the_deformation_layer(plate, bent_scan, tmp_path):
    import trimesh

    scan, cad = tmp_path / "plate_scan.ply", tmp_path / "plate.stl"
    save_points(scan, PointCloud(bent_scan[::4]))
    trimesh.Trimesh(plate.vertices, plate.faces).export(cad)
    init = tmp_path / "init.txt"
    np.savetxt(init, np.eye(4))
    p = scanqc(
        "inspect",
        scan,
        cad,
        "--tolerance",
        "0.05",
        "--scan-units",
        "mm",
        "--cad-units",
        "mm",
        "--init",
        init,
        "--flexible",
        "--stiffness",
        "20",
        "--out",
        tmp_path / "out",
        "--json",
        "-q",
    )
    out = json.loads(p.stdout)
    assert out["flexible"]["stiffness_length"] == 20 and out["flexible"]["max"] > 0.5
    head = (tmp_path / "out" / "deviation.ply").read_bytes()[:600].decode("latin-1")
    assert "property float deformation" in head
    assert "Bending taken out (--flexible)" in (tmp_path / "out" / "report.html").read_text()
    import subprocess

    pdf = subprocess.run(
        ["pdftotext", str(tmp_path / "out" / "report.pdf"), "-"], capture_output=True, text=True
    ).stdout
    assert "Bending taken out" in pdf
    p = scanqc("inspect", scan, cad, "--tolerance", "0.05", "--flexible", "--stiffness", "-1", "--json", "-q")
    assert p.returncode == 2 and "stiffness" in p.stderr


@pytest.mark.parametrize("stiffness", [1e-300, 0.05])
def test_a_stiffness_too_short_for_the_scan_is_refused_by_name(bent_scan, stiffness):
    """1e-300 mm: the node cells pass int64 (the keys wrapped and every point fell in one node, a rigid field
    reported as flexible). 0.05 mm on a scan at about 0.5 mm: a node for every point or so, a field that
    fits the noise (and a system of six unknowns a point). Both refused, naming the stiffness length."""
    from scanqc.registration.errors import ParameterError
    from scanqc.registration.inspection.flexible import deform

    X = bent_scan[:20_000]
    n = np.tile([0.0, 0.0, 1.0], (len(X), 1))
    with pytest.raises(ParameterError, match="stiffness length"):
        deform(X, X[:, 2] - 3.0, n, stiffness=stiffness, noise=0.005)
