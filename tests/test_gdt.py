"""Feature inspection: fits against a 50-digit reference, minimum zones against exact answers,
the NIST parts' PMI, datum frames, and synthetic scans with known errors end to end."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

from scanqc.registration.fit import lsq as fits
from scanqc.registration.fit import zone
from scanqc.registration.gdt import datums as dat
from scanqc.registration.gdt.evaluate import decide

from .partscan import sample

NIST = Path(__file__).resolve().parents[1] / "samples" / "cad" / "nist_pmi"
CTC1 = NIST / "nist_ctc_01_asme1_ap242.stp"
ROOT = Path(__file__).resolve().parents[1]


def _mp_gauss_newton(res, x0, iters=40):
    """Independent reference: Gauss-Newton in mpmath at 50 digits, central-difference Jacobian."""
    mp.mp.dps = 50
    x = mp.matrix([mp.mpf(float(v)) for v in x0])
    h = mp.mpf("1e-20")
    for _ in range(iters):
        r = res(x)
        J = mp.matrix(len(r), len(x))
        for k in range(len(x)):
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            rp, rm = res(xp), res(xm)
            for i in range(len(r)):
                J[i, k] = (rp[i] - rm[i]) / (2 * h)
        dx = mp.lu_solve(J.T * J, -(J.T * r))
        x = x + dx
        if mp.norm(dx) < mp.mpf("1e-40"):
            break
    return x


def _noisy(P, seed=0, s=0.01):
    return P + np.random.default_rng(seed).normal(0, s, P.shape)


def test_sphere_fit_matches_50_digit_reference():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(25, 3))
    P = _noisy(np.array([1.0, -2.0, 0.5]) + 3.0 * d / np.linalg.norm(d, axis=1)[:, None])
    Pm = [[mp.mpf(float(v)) for v in p] for p in P]
    ref = _mp_gauss_newton(
        lambda x: mp.matrix([mp.sqrt(sum((p[i] - x[i]) ** 2 for i in range(3))) - x[3] for p in Pm]), [1, -2, 0.5, 3]
    )
    f = fits.fit_sphere(P, [1.1, -1.9, 0.4], 2.9)
    assert np.allclose(f.params["center"], [float(ref[i]) for i in range(3)], atol=1e-9)
    assert f.params["diameter"] == pytest.approx(2 * float(ref[3]), abs=1e-9)


def test_cylinder_fit_matches_50_digit_reference():
    rng = np.random.default_rng(2)
    t, z = rng.uniform(0, 2 * np.pi, 30), rng.uniform(-5, 5, 30)
    P = _noisy(np.c_[0.3 + 2 * np.cos(t), -0.2 + 2 * np.sin(t), z] + np.outer(z, [0.02, -0.01, 0]))
    Pm = [[mp.mpf(float(v)) for v in p] for p in P]

    def res(x):  # axis through (x0, y0, 0) along (a, b, 1); radius x[4]
        d = [x[2], x[3], mp.mpf(1)]
        nd = mp.sqrt(sum(v * v for v in d))
        d = [v / nd for v in d]
        out = []
        for p in Pm:
            w = [p[0] - x[0], p[1] - x[1], p[2]]
            h = sum(w[i] * d[i] for i in range(3))
            out.append(mp.sqrt(sum((w[i] - h * d[i]) ** 2 for i in range(3))) - x[4])
        return mp.matrix(out)

    ref = _mp_gauss_newton(res, [0.3, -0.2, 0.02, -0.01, 2.0])
    f = fits.fit_cylinder(P, [0.25, -0.15, 0.0], [0.0, 0.0, 1.0], 4.1)
    d = f.params["axis_dir"] / f.params["axis_dir"][2]
    p = f.params["axis_point"] - f.params["axis_point"][2] * d  # the axis point at z = 0
    assert np.allclose([p[0], p[1], d[0], d[1]], [float(ref[i]) for i in range(4)], atol=1e-8)
    assert f.params["diameter"] == pytest.approx(2 * float(ref[4]), abs=1e-9)


def test_circle_plane_and_cone_fits_match_references():
    rng = np.random.default_rng(3)
    t = rng.uniform(0, 2 * np.pi, 20)
    C = _noisy(np.c_[1 + 5 * np.cos(t), 2 + 5 * np.sin(t), np.zeros(20)])
    C[:, 2] = 0.0
    Cm = [[mp.mpf(float(v)) for v in p] for p in C]
    ref = _mp_gauss_newton(
        lambda x: mp.matrix([mp.sqrt((p[0] - x[0]) ** 2 + (p[1] - x[1]) ** 2) - x[2] for p in Cm]), [1, 2, 5]
    )
    f = fits.fit_circle(C, [0, 0, 1.0], np.array([1.2, 1.8, 0]), 4.8)
    assert np.allclose(f.params["center"][:2], [float(ref[0]), float(ref[1])], atol=1e-9)
    assert f.params["diameter"] == pytest.approx(2 * float(ref[2]), abs=1e-9)
    # plane: the orthogonal LS plane is the smallest eigenvector of the scatter (50-digit eigen-solve)
    P = _noisy(np.c_[rng.uniform(-5, 5, (20, 2)), np.zeros(20)] @ np.array([[1, 0, 0.1], [0, 1, -0.2], [0, 0, 1.0]]))
    mp.mp.dps = 50
    c = [mp.fsum(mp.mpf(float(p[i])) for p in P) / len(P) for i in range(3)]
    S = mp.matrix(3, 3)
    for p in P:
        w = [mp.mpf(float(p[i])) - c[i] for i in range(3)]
        for i in range(3):
            for j in range(3):
                S[i, j] += w[i] * w[j]
    E, V = mp.eigsy(S)
    k = min(range(3), key=lambda i: E[i])
    n_ref = np.array([float(V[i, k]) for i in range(3)])
    n = fits.fit_plane(P).params["normal"]
    assert abs(abs(n @ n_ref) - 1) < 1e-12
    # cone: exact points are fitted exactly
    h, t = rng.uniform(1, 10, 200), rng.uniform(0, 2 * np.pi, 200)
    K = np.c_[h * np.tan(0.3) * np.cos(t), h * np.tan(0.3) * np.sin(t), h] + [1, 2, 3]
    fk = fits.fit_cone(K, [1.1, 2, 3.1], [0, 0.02, 1], 0.32)
    assert fk.params["half_angle"] == pytest.approx(0.3, abs=1e-9)
    assert np.allclose(fk.params["apex"], [1, 2, 3], atol=1e-7)


def _exact_flatness(P):
    """Minimum zone of a small set by enumeration: the zone is fixed by 3+1 or 2+2 points."""
    best = np.inf
    cands = [np.cross(P[b] - P[a], P[c] - P[a]) for a, b, c in itertools.combinations(range(len(P)), 3)]
    pairs = list(itertools.combinations(range(len(P)), 2))
    cands += [np.cross(P[b] - P[a], P[d] - P[c]) for (a, b), (c, d) in itertools.combinations(pairs, 2)]
    for n in cands:
        if np.linalg.norm(n) > 1e-12:
            r = P @ (n / np.linalg.norm(n))
            best = min(best, r.max() - r.min())
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_minimum_zone_flatness_is_exact_on_small_sets(seed):
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(0, 10, (10, 2)), rng.normal(0, 0.01, 10)] @ np.array([[1, 0, 0.3], [0, 1, 0], [0, 0, 1.0]])
    exact = _exact_flatness(P)
    assert zone.flatness(P, fits.fit_plane(P).params["normal"]) == pytest.approx(exact, abs=1e-10)
    assert exact <= np.ptp(fits.fit_plane(P).residuals) + 1e-15  # never wider than least squares


def test_the_zone_solver_writes_nothing():
    """The library never prints: HiGHS (through highspy) says nothing on stdout or stderr."""
    code = (
        "import numpy as np; from scanqc.registration.fit import zone; "
        "P = np.random.default_rng(0).normal(size=(300, 3)) * [10, 10, 0.01]; print(zone.flatness(P, [0, 0, 1.0]))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0 and p.stderr == "" and 0 < float(p.stdout) < 0.08, (p.stdout, p.stderr)


def test_minimum_zone_roundness_and_cylindricity_of_lobed_shapes():
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    a = 0.01
    Q = np.c_[(5 + a * np.cos(3 * t)) * np.cos(t), (5 + a * np.cos(3 * t)) * np.sin(t)]
    assert zone.circularity(Q + [0.003, -0.002], np.zeros(2)) == pytest.approx(2 * a, rel=1e-6)
    z = np.repeat(np.linspace(0, 20, 11), len(t))
    C = np.c_[np.tile(Q, (11, 1)), z]
    f = fits.fit_cylinder(C, [0.01, 0, 0], [0.001, 0, 1], 10.0)
    assert zone.cylindricity(C, f.params["axis_point"], f.params["axis_dir"]) == pytest.approx(2 * a, rel=1e-5)


def test_datum_frame_of_a_constructed_part_puts_it_back():
    """Three planes A (z=0), B (x=0), C (y=0); the 'scan' of them moved by a known rigid motion:
    the frame's transform moves it back."""
    R = np.array([[np.cos(0.1), -np.sin(0.1), 0], [np.sin(0.1), np.cos(0.1), 0], [0, 0, 1.0]])
    t = np.array([0.5, -0.3, 0.2])
    nom = [dat.DatumGeom("plane", np.zeros(3), np.array(n, float)) for n in ([0, 0, 1], [1, 0, 0], [0, 1, 0])]
    meas = [dat.DatumGeom("plane", R @ g.point + t, R @ g.direction) for g in nom]
    Rn, on, free = dat.frame(nom)
    Rm, om, _ = dat.frame(meas, fallback=(Rn, on))
    T = dat.align_transform((Rn, on), (Rm, om))
    assert not free
    p = np.array([3.0, 4.0, 5.0])
    assert np.allclose(T[:3, :3] @ (R @ p + t) + T[:3, 3], p, atol=1e-12)
    _, _, free1 = dat.frame(nom[:1])
    assert "rotation about the primary datum" in free1


def test_decision_rules():
    assert decide(0.09, 0.001, 0.1) == "pass"
    assert decide(0.099, 0.001, 0.1, rule="iso14253") == "not proven"
    assert decide(0.097, 0.001, 0.1, rule="iso14253") == "pass"
    assert decide(0.103, 0.001, 0.1, rule="iso14253") == "fail"
    assert decide(34.99, 0.001, 35.2, 35.0) == "fail"


@pytest.fixture(scope="module")
def ctc1():
    from scanqc.registration import load_mesh

    return load_mesh(CTC1)


def test_nist_ctc01_pmi_is_read(ctc1):
    pmi = ctc1.brep.pmi
    got = sorted((t.kind, round(t.tolerance, 6), t.datums) for t in pmi.tolerances)
    assert got == sorted(
        [
            ("position", 0.75, ("A", "B", "C")),
            ("position", 0.75, ("A", "B", "C")),
            ("profile_of_surface", 1.25, ("A", "B", "C")),
            ("profile_of_surface", 0.5, ("A",)),
            ("perpendicularity", 1.5, ("A",)),
            ("flatness", 0.2, ()),
        ]
    )
    assert (
        pmi.datums["A"].faces == (98,)
        and set(pmi.datums["B"].faces) == {90, 91}
        and set(pmi.datums["C"].faces) == {76, 77}
    )
    flat = next(t for t in pmi.tolerances if t.kind == "flatness")
    assert flat.faces == (98,) and ctc1.brep.face(98).kind == "plane"
    d = next(d for d in pmi.dimensions if d.kind == "diameter" and set(d.faces[0]) == {90, 91})
    assert (d.value, d.lower, d.upper) == (pytest.approx(35.0), pytest.approx(0.2), pytest.approx(0.0))
    kinds = [f.kind for f in ctc1.brep.faces]
    assert (kinds.count("plane"), kinds.count("cylinder"), kinds.count("cone")) == (56, 57, 4)
    assert ctc1.units == "mm" and len(ctc1.brep.triangle_face) == len(ctc1.faces)


def _inspect(mesh, P, rule="simple"):
    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance

    return inspect(P, mesh, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm", decision_rule=rule), seed=0)


@pytest.fixture(scope="module")
def ctc1_errors(ctc1):
    """CTC-01 scanned with datum B's bore enlarged 0.04, datum C's bore moved 0.03 in x and a 0.05
    bump on datum A (the flatness face), then moved by a rigid motion."""
    P, _ = sample(
        ctc1,
        120_000,
        errors={"enlarge": [((91, 90), 0.04)], "move": [((76, 77), (0.03, 0, 0))], "bump": [(98, 0.05, 40.0)]},
        seed=4,
    )
    a = 0.02
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return _inspect(ctc1, P @ R.T + [1.0, -2.0, 0.5], rule="iso14253")


@pytest.mark.slow
def test_known_errors_are_measured(ctc1_errors):
    r = ctc1_errors
    assert r.ok
    by_face = {fc: f for f in r.to_dict()["features"] for fc in f["faces"]}
    bore_b, bore_c = by_face[90], by_face[76]
    assert bore_b["measured"]["diameter"] == pytest.approx(35.04, abs=0.005)
    assert bore_c["deviation"]["location"] == pytest.approx(0.03, abs=0.01)
    assert bore_c["measured"]["diameter"] == pytest.approx(35.0, abs=0.005)  # moved, not resized
    flat = next(g for g in r.to_dict()["gdt"] if g["kind"] == "flatness")
    assert abs(flat["measured"] - 0.05) < 0.01  # the bump (the default low-pass takes the 0.002 noise's zone out)
    u = bore_c["uncertainty"]  # its location's uncertainty holds the best fit's own, larger far from the centre
    assert 0 < u["alignment"] <= u["location"]
    untouched = by_face[53]  # a d20 bore nobody touched
    assert untouched["deviation"]["size"] == pytest.approx(0.0, abs=0.005)
    size_b = next(d for d in r.to_dict()["dimensions"] if d["features"] == [bore_b["id"]])
    assert size_b["verdict"] == "fail" and r.verdict == "fail" and "diameter" in r.reason
    for g in r.to_dict()["gdt"]:
        assert g["verdict"] in ("pass", "fail", "not proven", "not evaluated")
        assert g["measured"] is None or g["uncertainty"] > 0


@pytest.mark.slow
def test_features_do_not_depend_on_the_scan_pose(ctc1, ctc1_errors):
    P = ctc1_errors.points_cad
    R = np.array([[1, 0, 0], [0, np.cos(0.5), -np.sin(0.5)], [0, np.sin(0.5), np.cos(0.5)]])
    again = _inspect(ctc1, P @ R.T + [40.0, 0, 0], rule="iso14253")
    a = {f["id"]: f for f in ctc1_errors.to_dict()["features"]}
    b = {f["id"]: f for f in again.to_dict()["features"]}
    for fid in a:
        if a[fid]["measured"] and "diameter" in a[fid]["measured"]:
            assert b[fid]["measured"]["diameter"] == pytest.approx(a[fid]["measured"]["diameter"], abs=2e-4)


def test_step_without_pmi_gives_features_and_an_empty_gdt(tmp_path):
    from scanqc.registration import load_mesh

    m = load_mesh(NIST / "nist_ctc_01_asme1_ap203.stp")
    P, _ = sample(m, 40_000, seed=1)
    r = _inspect(m, P)
    d = r.to_dict()
    assert r.ok and d["gdt"] == [] and len(d["features"]) > 50
    assert sum("no semantic PMI" in n for n in d["part_notes"]) == 1


def test_cli_writes_features_and_refuses_a_broken_step(tmp_path, ctc1):
    import open3d as o3d

    P, _ = sample(ctc1, 60_000, seed=2)
    scan = tmp_path / "scan.ply"
    o3d.io.write_point_cloud(str(scan), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P)))
    out = tmp_path / "out"
    out.mkdir()
    cli = (
        [str(ROOT / ".venv" / "bin" / "scanqc")]
        if (ROOT / ".venv" / "bin" / "scanqc").exists()
        else [sys.executable, "-m", "scanqc.app.cli"]
    )
    run = subprocess.run(
        [
            *cli,
            "inspect",
            str(scan),
            str(CTC1),
            "--tolerance",
            "0.1",
            "--scan-units",
            "mm",
            "--json",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    s = json.loads(run.stdout)
    assert {"features", "gdt", "dimensions"} <= set(s) and len(s["gdt"]) == 6
    assert (out / "features.csv").read_text().count("\n") == len(s["features"]) + 1
    assert "GD&amp;T" in (out / "report.html").read_text()
    bad = tmp_path / "broken.stp"
    bad.write_text("ISO-10303-21;\nHEADER;\nthis is not step\n")
    run = subprocess.run([*cli, "inspect", str(scan), str(bad), "--tolerance", "0.1"], capture_output=True, text=True)
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1


def test_a_tight_map_tolerance_does_not_clip_a_feature(ctc1):
    """The assignment band does not shrink with the colour map's tolerance: an enlarged bore is
    measured at its size with a 0.004 band too."""
    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance

    P, _ = sample(ctc1, 60_000, errors={"enlarge": [((91, 90), 0.04)]}, seed=5)
    r = inspect(P, ctc1, config=InspectConfig(Tolerance.symmetric(0.004), scan_units="mm"), seed=0)
    bore = next(f for f in r.to_dict()["features"] if 90 in f["faces"])
    assert bore["measured"]["diameter"] == pytest.approx(35.04, abs=0.005)


def test_a_feature_displaced_beyond_the_band_is_refused_not_fitted(ctc1):
    P, _ = sample(ctc1, 60_000, errors={"move": [((76, 77), (4.0, 0, 0))]}, seed=6)
    r = _inspect(ctc1, P)
    bore = next(f for f in r.to_dict()["features"] if 76 in f["faces"])
    assert bore["measured"] is None and "farther than" in bore["reason"]
    size = next(d for d in r.to_dict()["dimensions"] if set(d["faces"][0]) == {76, 77})
    assert size["verdict"] == "not evaluated" and size["measured"] is None


def test_align_datums_puts_the_map_on_the_drawing_frame(ctc1):
    """Datums B and C (two bores) scanned 0.05 off in y: the best fit spreads the error, the datum
    alignment puts both datum axes back on their nominals (origin from B, clocking from C)."""
    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance

    P, _ = sample(ctc1, 80_000, errors={"move": [((91, 90), (0, 0.05, 0)), ((76, 77), (0, 0.05, 0))]}, seed=7)
    cfg = InspectConfig(Tolerance.symmetric(0.1), scan_units="mm", reference="datums")
    r = inspect(P, ctc1, config=cfg, seed=0)
    assert r.ok and "map on the datums A|B|C" in r.reason
    by_face = {fc: f for f in r.to_dict()["features"] for fc in f["faces"]}
    assert by_face[90]["deviation"]["location"] < 0.005 and by_face[76]["deviation"]["location"] < 0.005
    best = _inspect(ctc1, P)
    assert {fc: f for f in best.to_dict()["features"] for fc in f["faces"]}[90]["deviation"]["location"] > 0.03
    assert not np.allclose(r.T_cad_scan, best.T_cad_scan, atol=1e-3)


def test_align_datums_without_pmi_is_not_inspected():
    from scanqc.registration import InspectConfig, inspect, load_mesh
    from scanqc.registration.inspection.statistics import Tolerance

    m = load_mesh(NIST / "nist_ctc_01_asme1_ap203.stp")
    P, _ = sample(m, 30_000, seed=8)
    r = inspect(P, m, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm", reference="datums"), seed=0)
    assert r.status == "failed" and r.verdict is None and "datum" in r.reason and r.part is None


def test_a_cad_mesh_is_segmented_into_its_primitives(ctc1):
    """CTC-01's tessellation as a plain mesh (an STL: no B-rep): planes and cylinders come back with
    their exact sizes (the tessellation's vertices lie on the surfaces); the bunny is no CAD."""
    from scanqc.registration import load_mesh
    from scanqc.registration.cad.segment import looks_like_cad, segment
    from scanqc.registration.geometry import Mesh

    stl = Mesh(ctc1.vertices, ctc1.faces, "ctc01.stl", units="mm")
    assert looks_like_cad(stl)
    b = segment(stl)
    kinds = [f.kind for f in b.faces]
    assert kinds.count("plane") >= 30 and kinds.count("cylinder") >= 20  # (coplanar B-rep faces merge)
    diameters = {round(f.params["diameter"], 6) for f in b.faces if f.kind == "cylinder"}
    assert {20.0, 25.0, 35.0, 40.0} <= diameters
    bunny = load_mesh(
        Path(__file__).resolve().parents[1] / "samples" / "bunny" / "reconstruction" / "bun_zipper_res2.ply"
    )
    assert not looks_like_cad(bunny)


def test_an_stl_part_gets_its_features_measured(ctc1):
    from scanqc.registration.geometry import Mesh

    P, _ = sample(ctc1, 60_000, errors={"enlarge": [((91, 90), 0.04)]}, seed=10)
    r = _inspect(Mesh(ctc1.vertices, ctc1.faces, "ctc01.stl", units="mm"), P)
    d = r.to_dict()
    assert r.ok and d["gdt"] == [] and any("segmentation" in n for n in d["part_notes"])
    bore = min(
        (f for f in d["features"] if f["type"] == "cylinder" and f["measured"]),
        key=lambda f: np.linalg.norm(np.asarray(f["nominal"]["axis_point"][:2]) - [-325, -175]),
    )
    assert bore["nominal"]["diameter"] == pytest.approx(35.0, abs=1e-6)
    assert bore["measured"]["diameter"] == pytest.approx(35.04, abs=0.005)
    assert all(f["type"] != "freeform" for f in d["features"])


def test_views_label_the_datums_and_the_failing_features(ctc1_errors):
    from scanqc.app.report.gdt import view_labels

    labels = dict(view_labels(ctc1_errors))
    assert "datum B · diameter 1 FAIL" in labels and "datum A" in labels  # the drawing's names, no feature ids
    assert np.linalg.norm(labels["datum B · diameter 1 FAIL"][:2] - [-325, -175]) < 1.0


def _plane_point(mesh, normal):
    """The centroid of the largest plane face whose outward normal is ``normal``, and that face."""
    faces = [
        f
        for f in mesh.brep.faces
        if f.kind == "plane" and np.dot(f.params["normal"], normal) * (1 if f.outward else -1) > 0.999
    ]
    f = max(faces, key=lambda f: f.area)
    tri = mesh.faces[mesh.brep.triangle_face == f.index]
    return mesh.vertices[tri].mean(1).mean(0), f


def test_rps_alignment_puts_the_reference_points_on_the_cad(ctc1):
    """3-2-1 on CTC-01: three points on the top face (along z), two on the largest +x face, one on the
    largest +y face; that +x face scanned 0.05 out: the RPS alignment moves the part 0.05 back in x."""
    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance

    top, _ = _plane_point(ctc1, [0, 0, 1])
    side, fx = _plane_point(ctc1, [1, 0, 0])
    front, _ = _plane_point(ctc1, [0, 1, 0])
    pts = [top + [d, e, 0] for d, e in ((-150, 0), (150, 60), (0, -80))]
    specs = (
        [",".join(f"{v:.6f}" for v in p) for p in pts]
        + [",".join(f"{v:.6f}" for v in (*(side + [0, dy, 0]), 1, 0, 0)) for dy in (-5, 5)]
        + [",".join(f"{v:.6f}" for v in front)]
    )
    P, fid = sample(ctc1, 80_000, errors={"move": [((fx.index,), (0.05, 0, 0))]}, seed=11)
    cfg = InspectConfig(Tolerance.symmetric(0.1), scan_units="mm", reference="rps", rps=tuple(specs), features=False)
    r = inspect(P, ctc1, config=cfg, seed=0)
    assert r.ok and "RPS" in r.reason
    on_side = fid == fx.index
    assert abs(np.median(r.deviations[on_side])) < 0.005  # the reference face is where the CAD says
    best = _inspect(ctc1, P)
    assert np.median(best.deviations[on_side]) > 0.04  # the best fit left it out by its 0.05
    few = InspectConfig(
        Tolerance.symmetric(0.1), scan_units="mm", reference="rps", rps=tuple(specs[:3]), features=False
    )
    r2 = inspect(P, ctc1, config=few, seed=0)
    assert r2.status == "failed" and "fix 3 of the 6 degrees of freedom" in r2.reason


def test_a_form_filter_takes_the_noise_out_of_the_zone(ctc1):
    """The 0.05 bump on the flatness face: unfiltered the minimum zone holds the 0.002 noise's own
    zone too; over 16 neighbours it reads the bump within 0.01, and the least-squares values stay."""
    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance

    P, _ = sample(ctc1, 120_000, errors={"bump": [(98, 0.05, 40.0)]}, seed=12)
    raw, filt = (
        inspect(P, ctc1, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm", form_filter=k), seed=0)
        for k in (0, 16)
    )
    flat = lambda r: next(g for g in r.to_dict()["gdt"] if g["kind"] == "flatness")["measured"]  # noqa: E731
    assert flat(raw) > 0.058 and abs(flat(filt) - 0.05) < 0.01
    assert any("low-pass over 16" in n for n in filt.to_dict()["part_notes"])
    a, b = ({f["id"]: f for f in r.to_dict()["features"]} for r in (raw, filt))
    for i, f in a.items():  # sizes and locations are the least-squares fit's, filter or not (two runs agree to
        # ~1e-9 mm only: the alignment's threaded reductions)
        if f["measured"]:
            for key in ("diameter", "point", "axis_point", "normal"):
                if key in f["measured"]:
                    assert np.allclose(f["measured"][key], b[i]["measured"][key], rtol=0, atol=1e-6), (i, key)


@pytest.mark.slow
def test_a_pose_the_global_alignment_cannot_decide_is_decided_by_the_surface_fit(ctc1):
    """CTC-01 in some random poses: the global alignment (on points sampled from the CAD) refines two poses alike
    and refuses as ambiguous. The inspection does not stop there: both poses are fitted to the CAD's own
    triangles and the better one kept, which is the true pose. (Which poses those are depends on the global
    stage's draws: with today's, 3 of seeds 0-15, these three, each an undecided alignment and the right pose in
    the end; the other 13 aligned at once, right too.)"""
    from scipy.spatial.transform import Rotation

    from scanqc.registration import InspectConfig, inspect
    from scanqc.registration.inspection.statistics import Tolerance
    from scanqc.registration.transforms import apply, invert, make_transform, pose_error

    undecided = 0
    for seed in (4, 5, 9):
        P, _ = sample(ctc1, 60_000, seed=seed)
        M = make_transform(
            Rotation.random(random_state=seed).as_matrix(), np.random.default_rng(seed).normal(size=3) * 100
        )
        r = inspect(apply(M, P), ctc1, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"), seed=0)
        assert r.status == "ok", r.reason
        rot, trans = pose_error(r.T_cad_scan, invert(M))
        assert rot < 0.001 and trans < 0.001
        if not r.alignment.ok:
            assert r.alignment.diagnostics["checks"]["only_ambiguous"] and r.alignment.runner_up is not None
            assert "told them apart" in r.symmetry.note("alignment_undecided").message
            assert any(c.pose == "global alignment's runner-up" for c in r.symmetry.candidates)
            undecided += 1
    assert undecided >= 2  # the case this guards is met


def test_only_a_doubt_between_two_poses_is_passed_on():
    from scanqc.registration.inspection.pose import _undecided
    from scanqc.registration.pairwise.result import RegistrationResult

    def result(status, only_ambiguous, runner_up):
        return RegistrationResult(
            status=status,
            reason="r",
            T_target_source=np.eye(4),
            fitness=1.0,
            inlier_rmse=0.0,
            overlap=1.0,
            inlier_distance=1.0,
            voxel_size=1.0,
            method="point_to_plane",
            icp_levels=(),
            global_stage=None,
            timings={},
            diagnostics={"checks": {"only_ambiguous": only_ambiguous}},
            runner_up=runner_up,
        )

    other = np.diag([-1.0, -1.0, 1.0, 1.0])
    assert _undecided(None) == () and _undecided(result("ok", False, None)) == ()
    assert _undecided(result("failed", False, other)) == ()  # another check failed too: refused as before
    assert _undecided(result("failed", True, None)) == ()
    (start,) = _undecided(result("failed", True, other))
    assert start.label == "global alignment's runner-up" and start.T is other


@pytest.mark.parametrize("tilt_deg", [0.0, 0.4, 1.5])
def test_the_angle_between_two_faces_is_measured(ctc1, tilt_deg):
    """CTC-01's 60 +/- 0.5 degree angle between faces 18 and 16, with face 16 tilted by a known angle: the
    measured angle is the one the tilted normals make (known to the hundredth of a degree) and judged
    against the drawing's limits."""
    a = np.radians(tilt_deg)
    P, _ = sample(ctc1, 60_000, errors={"tilt": [(16, a)]} if tilt_deg else None, seed=3)
    r = _inspect(ctc1, P)
    dim = next(d for d in r.to_dict()["dimensions"] if d["kind"] == "angle_between")
    n18, n16 = (np.asarray(ctc1.brep.face(i).params["normal"], float) for i in (18, 16))
    axis = np.cross(n16, [1.0, 0, 0] if abs(n16[0]) < 0.9 else [0, 1.0, 0])  # the tilt's axis (tests/partscan.py)
    axis /= np.linalg.norm(axis)
    tilted = n16 - np.tan(a) * np.cross(axis, n16)
    between = np.degrees(np.arccos(abs(n18 @ tilted) / np.linalg.norm(tilted)))
    expected = min((between, 180 - between), key=lambda v: abs(v - 60.0))
    assert dim["measured"] == pytest.approx(expected, abs=0.02) and dim["uncertainty"] < 0.01
    assert len(dim["features"]) == 2
    assert dim["verdict"] == ("pass" if abs(expected - 60.0) < 0.5 - 0.02 else "fail"), (expected, dim)


def _box_context(targets: dict, X):
    """A 100 x 60 x 40 box as the part, datums set up by point targets only, and the scan X."""
    from scanqc.registration.cad.pmi import Datum, Pmi
    from scanqc.registration.gdt.context import Context as _Context
    from scanqc.registration.geometry import Mesh
    from scanqc.registration.inspection.deviation import Surface

    V = np.array([[x, y, z] for x in (0.0, 100.0) for y in (0.0, 60.0) for z in (0.0, 40.0)])
    F = np.array(
        [
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
        ]
    )
    mesh = Mesh(V, F, "box")
    pmi = Pmi(datums={k: Datum(k, (), tuple(map(tuple, t))) for k, t in targets.items()})
    return _Context(X, np.zeros(len(X)), [], mesh, Surface(mesh), 1.0, pmi, 0.0)


def _box_scan(shift_y_face: float = 0.0, shift_far_x_face: float = 0.0):
    """Points on the box's z = 0, x = 0, x = 100 and y = 0 faces (1 mm grid): the y = 0 face moved by
    ``shift_y_face`` along y, the x = 100 face by ``shift_far_x_face`` along x."""
    g = np.arange(0.5, 100.0, 1.0)
    h = np.arange(0.5, 40.0, 1.0)
    bottom = np.array([[x, y, 0.0] for x in g for y in g[g < 60]])
    side_x = np.array([[0.0, y, z] for y in g[g < 60] for z in h])
    far_x = side_x + [100.0 + shift_far_x_face, 0, 0]
    side_y = np.array([[x, shift_y_face, z] for x in g for z in h])
    return np.vstack([bottom, side_x, side_y, far_x])


def test_datums_from_point_targets_fix_what_they_touch():
    """3-2-1 targets on a box: three on the bottom (A), two on the x = 0 side (B), one on the y = 0 side (C).
    Moving the scanned y = 0 face by 0.3 moves the frame by 0.3 along y only; nothing is left free."""
    targets = {
        "A": [[20.0, 10, 0], [80.0, 10, 0], [50.0, 50, 0]],
        "B": [[0.0, 10, 20], [0.0, 50, 20]],
        "C": [[50.0, 0, 20]],
    }
    for shift in (0.0, 0.3):
        ctx = _box_context(targets, _box_scan(shift))
        T, u, free, _ = ctx.frame(("A", "B", "C")).value
        assert free == [] and u < 1e-6
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-9)
        np.testing.assert_allclose(T[:3, 3], [0.0, -shift, 0.0], atol=1e-9)


def test_targets_on_two_opposed_faces_set_up_the_centre_plane():
    """B from two targets on each x side (as NIST CTC-02's B): the plane centred between the contacts. The
    x = 100 side scanned 0.4 farther out moves the centre, and so the frame, by 0.2 along x."""
    targets = {
        "A": [[20.0, 10, 0], [80.0, 10, 0], [50.0, 50, 0]],
        "B": [[0.0, 10, 20], [0.0, 50, 20], [100.0, 10, 20], [100.0, 50, 20]],
        "C": [[50.0, 0, 20]],
    }
    for shift in (0.0, 0.4):
        ctx = _box_context(targets, _box_scan(shift_far_x_face=shift))
        T, _, free, got = ctx.frame(("A", "B", "C")).value
        assert free == [] and got[1][0].point[0] == pytest.approx(50.0)
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-9)
        np.testing.assert_allclose(T[:3, 3], [-shift / 2, 0.0, 0.0], atol=1e-9)


def test_targets_that_set_up_no_datum_are_refused_with_the_reason():
    ctx = _box_context({"B": [[0.0, 10, 20], [50.0, 0, 20], [50.0, 30, 0]]}, _box_scan())  # three ways
    assert "lie on faces that face more than two ways" in ctx.datum("B").why
    far = _box_context({"C": [[50.0, 0, 20]]}, _box_scan()[:3000])  # the scan has no points near the target
    assert "too few scan points at its targets" in far.datum("C").why


def _banana(n: int, sagitta: float, seed: int = 1, noise: float = 0.0, half: bool = False):
    """A 10 mm radius, 100 mm long cylinder along z whose axis is bowed by ``sagitta`` along x (a parabola,
    the ends on the z axis): every generatrix and the derived median line bowed by the sagitta."""
    rng = np.random.default_rng(seed)
    z, a = rng.uniform(0, 100, n), rng.uniform(0, np.pi if half else 2 * np.pi, n)
    P = np.c_[10 * np.cos(a) + sagitta * (1 - (2 * (z - 50) / 100) ** 2), 10 * np.sin(a), z]
    return P + rng.normal(0, noise, P.shape)


def test_line_zone_is_the_exact_minimum_zone_of_a_profile():
    from scanqc.registration.gdt.lines import line_zone

    t = np.linspace(-50, 50, 2001)
    assert line_zone(t, 0.1 * (1 - (2 * t / 100) ** 2) + 0.003 * t) == pytest.approx(
        0.1 * np.cos(np.arctan(0.003)), rel=1e-6
    )
    band = np.random.default_rng(0).uniform(-0.01, 0.01, len(t))
    assert line_zone(t, 0.02 * t + band) == pytest.approx(
        0.02 / np.hypot(1, 0.02), rel=0.01
    )  # tilted: its width across
    assert line_zone(t, np.zeros_like(t)) == 0.0


@pytest.mark.parametrize("half", [False, True])
def test_straightness_of_a_bowed_cylinder(half):
    """Line elements and the derived median line of a cylinder bowed 0.08: both about 0.08 (the median line
    from 21 thin sections, the end ones 1.2 mm in: 0.076), seen whole or from one side; a straight one ~0."""
    from scanqc.registration.gdt.lines import cylinder_elements, median_line

    P, z, d = _banana(40_000, 0.08, half=half), np.zeros(3), np.array([0, 0, 1.0])
    elements, n, fewest = cylinder_elements(P, z, d)
    assert elements == pytest.approx(0.08, rel=0.01) and n == (5 if half else 8) and fewest >= 10
    line, sections, _ = median_line(P, z, d, 10.0)
    assert line == pytest.approx(0.0762, abs=0.001) and sections == 21
    straight = _banana(40_000, 0.0, noise=0.002)
    assert median_line(straight, z, d, 10.0)[0] < 0.003 and cylinder_elements(straight, z, d)[0] < 0.02


def test_symmetry_is_twice_the_median_points_offset():
    from scanqc.registration.gdt.lines import symmetry

    rng = np.random.default_rng(0)
    side = lambda y: np.c_[rng.uniform(0, 50, 5000), np.full(5000, y), rng.uniform(0, 20, 5000)]  # noqa: E731
    for a, b, expected in ((-5.0, 5.0, 0.0), (-5.0, 5.06, 0.06), (-4.9, 5.1, 0.2)):
        value, cells = symmetry(side(a), side(b), np.zeros(3), np.array([0, 1.0, 0]), 5.0)
        assert value == pytest.approx(expected, abs=1e-9) and cells == 40
    assert symmetry(side(-5.0)[:4], side(5.0)[:4] + [100, 0, 0], np.zeros(3), np.array([0, 1.0, 0]), 5.0)[0] is None


def test_symmetry_of_a_width_feature_on_its_datums():
    """The box's two x sides as a width feature, its datum frame from point targets (A bottom, B the x = 0 side,
    C the y = 0 side): the x = 100 side scanned 0.3 farther out moves the median points 0.15, symmetry 0.3."""
    from scanqc.registration.cad.pmi import GeomTolerance
    from scanqc.registration.gdt.context import Context as _Context
    from scanqc.registration.gdt.features import Feature
    from scanqc.registration.gdt.part import judge_tolerance

    targets = {
        "A": [[20.0, 10, 0], [80.0, 10, 0], [50.0, 50, 0]],
        "B": [[0.0, 10, 20], [0.0, 50, 20]],
        "C": [[50.0, 0, 20]],
    }
    tol = GeomTolerance("sym", "symmetry", 0.2, ("A", "B", "C"), (201, 202))
    for shift, verdict in ((0.0, "pass"), (0.3, "fail")):
        base = _box_context(targets, _box_scan(shift_far_x_face=shift))
        X = base.X
        sides = [np.flatnonzero(np.abs(X[:, 0] - x) < 1.0) for x in (0.0, 100.0)]
        fs = [
            Feature(
                f"F{k}",
                "plane",
                (201 + k,),
                {"normal": [-1.0 + 2 * k, 0, 0], "point": [100.0 * k, 30, 20]},
                idx,
                fit=fits.fit_plane(X[idx], normal_hint=np.array([-1.0 + 2 * k, 0, 0])),
            )
            for k, idx in enumerate(sides)
        ]
        ctx = _Context(X, base.dev, fs, base.mesh, base.surface, 1.0, base.pmi, 0.0)
        got = judge_tolerance(tol, ctx, "simple")
        assert got.measured == pytest.approx(shift, abs=1e-9) and got.verdict == verdict, got
        assert "median points of" in got.reason
    one = judge_tolerance(GeomTolerance("sym", "symmetry", 0.2, ("A", "B", "C"), (201,)), ctx, "simple")
    assert one.verdict == "not evaluated" and "width feature" in one.reason and one.problem.code == "not_evaluated"


@pytest.mark.slow
def test_straightness_on_a_nist_part_end_to_end(ctc1):
    """CTC-01 with the d20 bore of faces 53/54 bowed 0.04 and datum A's face bowed 0.04, straightness tolerances
    added to its PMI: the bowed ones are measured near 0.04 and fail their 0.03, the untouched bore (51/52)
    passes; every value says what it was measured on."""
    from dataclasses import replace

    from scanqc.registration.cad.pmi import GeomTolerance

    b = ctc1.brep
    n98 = np.asarray(b.face(98).params["normal"], float)
    extra = (
        GeomTolerance("S1", "straightness", 0.03, (), (53, 54), diameter_zone=True),
        GeomTolerance("S2", "straightness", 0.03, (), (98,)),
        GeomTolerance("S3", "straightness", 0.03, (), (51, 52), diameter_zone=True),
        GeomTolerance("S4", "straightness", 0.03, (), (51, 52)),
    )
    mesh = replace(ctc1, brep=replace(b, pmi=replace(b.pmi, tolerances=b.pmi.tolerances + extra)))
    P, _ = sample(ctc1, 400_000, errors={"bow": [((53, 54), 0.04, (1.0, 0, 0)), ((98,), 0.04, n98)]}, seed=4)
    got = {g["name"]: g for g in _inspect(mesh, P).to_dict()["gdt"] if g["name"] in ("S1", "S2", "S3", "S4")}
    assert got["S1"]["measured"] == pytest.approx(0.04, rel=0.2) and got["S1"]["verdict"] == "fail"
    assert "derived median line (21 cross-sections" in got["S1"]["reason"]
    assert got["S2"]["measured"] == pytest.approx(0.04, rel=0.1) and got["S2"]["verdict"] == "fail"
    assert "both in-plane principal directions" in got["S2"]["reason"]
    for k in ("S3", "S4"):
        assert got[k]["measured"] < 0.005 and got[k]["verdict"] == "pass" and got[k]["uncertainty"] > 0
