"""Meshes people can use (pymeshlab): the ten bunny scans to a watertight mesh within 0.5 mm of
Stanford's zippered model, and a CAD mesh with holes repaired before inspection."""

import json

import numpy as np
import pytest

from scanqc.registration import Mesh, load_mesh
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.mesh.watertight import make_watertight
from scanqc.registration.transforms import apply, read_stanford_conf

from .conftest import BUNNY, SAMPLES
from .test_cli import scanqc

pytestmark = pytest.mark.slow  # ten bunny scans fused and repaired

TEN = ("bun000", "bun045", "bun090", "bun180", "bun270", "bun315", "chin", "ear_back", "top2", "top3")


def closed(mesh: Mesh) -> bool:
    import trimesh

    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    return bool(tm.is_watertight and tm.is_winding_consistent)


def mean_gap(a: Mesh, b: Mesh, n: int = 30_000) -> float:
    """Mean distance from area-uniform samples of ``a`` to the surface of ``b``."""
    pts = a.sample_points(float(np.sqrt(a.area / n)), seed=0, max_points=n).points
    return float(np.abs(Surface(b).signed_distance(pts).distance).mean())


def test_ten_bunny_scans_to_a_watertight_mesh_near_the_zippered_model(tmp_path):
    p = scanqc(
        "stitch",
        *[BUNNY / f"{n}.ply" for n in TEN],
        "--out",
        tmp_path,
        "--fuse",
        "poisson",
        "--watertight",
        "--max-triangles",
        "100000",
        "--json",
        "-q",
        timeout=900,
    )
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    rep = d["mesh_info"]["repair"]  # "mesh" is the file's path
    assert rep["watertight"] and rep["triangles_after"] <= 100_000 and rep["boundary_edges_after"] == 0, rep
    mesh = load_mesh(tmp_path / "fused.ply")
    assert closed(mesh) and len(mesh.faces) <= 100_000
    conf = read_stanford_conf(str(BUNNY / "bun.conf"))
    ours = Mesh(
        apply(conf["bun000.ply"], mesh.vertices), mesh.faces, "ours"
    )  # world: bun000's frame -> the zippered model's
    zipper = load_mesh(BUNNY / "reconstruction" / "bun_zipper.ply")
    there, back = mean_gap(ours, zipper), mean_gap(zipper, ours)
    print(f"fused -> zippered {1000 * there:.3f} mm mean, zippered -> fused {1000 * back:.3f} mm mean")
    assert there < 0.0005 and back < 0.0005


def _holed_cad(rng) -> tuple[Mesh, Mesh]:
    """featuretype.STL (closed) with three holes punched and a dangling fin on one edge."""
    m = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    c = m.vertices[m.faces].mean(1)
    drop = np.zeros(len(m.faces), bool)
    for q in c[rng.choice(len(c), 3, replace=False)]:
        drop |= np.linalg.norm(c - q, axis=1) < 0.2
    fin = [[m.faces[0][0], m.faces[0][1], len(m.vertices)]]  # a third face on an edge: non-manifold
    return m, Mesh(np.vstack([m.vertices, [[0.0, 0.0, 5.0]]]), np.vstack([m.faces[~drop], fin]), "holed")


def test_repair_closes_holes_and_keeps_the_shape(rng):
    import trimesh

    whole, holed = _holed_cad(rng)
    assert not closed(holed)
    fixed, rep = make_watertight(holed)
    assert rep.watertight and closed(fixed) and rep.boundary_edges_before > 0 and rep.non_manifold_before > 0
    v0 = trimesh.Trimesh(whole.vertices, whole.faces, process=False).volume
    v1 = trimesh.Trimesh(fixed.vertices, fixed.faces, process=False).volume
    assert abs(v1 - v0) / v0 < 0.01  # the fills are nearly where the removed faces were
    assert mean_gap(fixed, whole) < 1e-3  # inches: the fin is gone, the rest untouched


def test_inspect_repair_cad_says_so_in_the_report(tmp_path, rng):
    from scanqc.registration import save_mesh

    _, holed = _holed_cad(rng)
    save_mesh(tmp_path / "holed.stl", holed)
    out = tmp_path / "out"
    out.mkdir()
    p = scanqc(
        "inspect",
        SAMPLES / "scans" / "featuretype_scan.ply",
        tmp_path / "holed.stl",
        "--tolerance",
        "0.01",
        "--repair-cad",
        "--no-features",
        "--no-csv",
        "--out",
        out,
        "--json",
        "-q",
    )
    assert p.returncode in (0, 1), p.stderr
    d = json.loads(p.stdout)
    assert d["report"]["cad_repair"].startswith("watertight and manifold")
    assert "CAD mesh repaired" in (out / "report.html").read_text()
    with pytest.raises(AssertionError):  # and without it, the same CAD is not quietly repaired
        assert (
            "cad_repair"
            in json.loads(
                scanqc(
                    "inspect",
                    SAMPLES / "scans" / "featuretype_scan.ply",
                    tmp_path / "holed.stl",
                    "--tolerance",
                    "0.01",
                    "--no-features",
                    "--json",
                    "-q",
                ).stdout
            )["report"]
        )


def test_an_inconsistent_winding_is_made_consistent_and_outward():
    """The winding fix MeshLab sometimes leaves to trimesh (after decimation): a closed icosphere with a
    third of its faces flipped comes back consistent, every normal outward (it needs networkx)."""
    import trimesh

    from scanqc.registration.mesh.watertight import _winding_fixed

    sphere = trimesh.creation.icosphere(subdivisions=3)
    F = np.array(sphere.faces)
    F[::3] = F[::3, ::-1]
    V2, F2 = _winding_fixed(np.asarray(sphere.vertices), F)
    tm = trimesh.Trimesh(V2, F2, process=False)
    assert tm.is_winding_consistent and tm.volume > 0
    assert np.all(np.einsum("ij,ij->i", tm.face_normals, tm.triangles_center) > 0)


def _flawed_first(monkeypatch, n_flawed: int) -> list:
    """MeshLab's decimation made to leave a hole (one face taken out) on its first ``n_flawed`` runs."""
    import pymeshlab

    import scanqc.registration.mesh.watertight as W

    runs, real = [], W._decimate

    def flawed(ms, target, max_triangles, max_hole_edges):
        real(ms, target, max_triangles, max_hole_edges)
        runs.append(target)
        if len(runs) <= n_flawed:
            m = ms.current_mesh()
            V, F = m.vertex_matrix(), m.face_matrix()[1:]
            ms.clear()
            ms.add_mesh(pymeshlab.Mesh(V, F))

    monkeypatch.setattr(W, "_decimate", flawed)
    return runs


def test_a_flawed_decimation_is_tried_again_and_a_lasting_flaw_is_said(monkeypatch):
    """The CI's ten-bunny stitch once came back 'not watertight' from a decimation MeshLab did not mend:
    the decimation is tried again from the closed mesh (a target a little lower), and a mesh that
    still does not check out is reported so, never called watertight."""
    whole = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    runs = _flawed_first(monkeypatch, 1)
    fixed, rep = make_watertight(whole, max_triangles=2000)
    assert len(runs) == 2 and runs[1] < runs[0] == 2000
    assert rep.watertight and rep.decimated and closed(fixed) and len(fixed.faces) <= 2000
    runs = _flawed_first(monkeypatch, 99)
    broken, rep = make_watertight(whole, max_triangles=2000)
    assert len(runs) == 4 and not rep.watertight and rep.boundary_edges_after > 0 and not closed(broken)
    assert "NOT watertight" in rep.summary


def _klein_bottle(n: int = 60, m: int = 31) -> Mesh:
    """A closed manifold no winding can orient: the figure-8 Klein bottle (m odd: no two samples meet
    where the immersion crosses itself), glued with its twist where u wraps around."""
    u = np.arange(n) * 2 * np.pi / n
    v = np.arange(m) * 2 * np.pi / m
    U, W = np.meshgrid(u, v, indexing="ij")
    r = 3.0 + np.cos(U / 2) * np.sin(W) - np.sin(U / 2) * np.sin(2 * W)
    V = np.c_[
        (r * np.cos(U)).ravel(),
        (r * np.sin(U)).ravel(),
        (np.sin(U / 2) * np.sin(W) + np.cos(U / 2) * np.sin(2 * W)).ravel(),
    ]

    def vid(i, j):
        twist = i >= n  # past u = 2 pi the bottle meets its start with v reversed
        return np.where(twist, 0, i) * m + np.where(twist, -j, j) % m

    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
    return Mesh(V, np.r_[np.c_[a, b, c], np.c_[a, c, d]], "klein")


def test_a_one_sided_surface_is_cut_where_it_twists_and_closed():
    """What made CI's ten-bunny stitch 'NOT watertight' (in 5 of 9 runs measured here): a Poisson surface
    closed and manifold but one-sided, which no winding fix can orient. The repair cuts it open
    along the twist and closes the hole: two-sided, closed, consistent, outward."""
    import trimesh

    klein = _klein_bottle()
    tm = trimesh.Trimesh(klein.vertices, klein.faces, process=False)
    assert tm.is_watertight
    trimesh.repair.fix_winding(tm)
    assert not tm.is_winding_consistent  # one-sided: no winding is consistent
    fixed, rep = make_watertight(klein)
    assert rep.watertight and closed(fixed) and rep.boundary_edges_before == 0 and rep.non_manifold_before == 0
    assert 0.8 * len(klein.faces) < len(fixed.faces) < len(klein.faces)  # only a band around the twist replaced
    assert trimesh.Trimesh(fixed.vertices, fixed.faces, process=False).volume > 0
