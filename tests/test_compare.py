"""Scan-to-scan comparison (issue 34) on real scans with known answers: two Stanford bunny scans placed by
bun.conf (their overlap is one surface seen twice) show no change beyond the noise; a smooth bump of known
height put into one is found where it is, with its height, and adds no change elsewhere; C2C equals a
brute-force nearest neighbour; clouds that do not overlap say so; bad parameters and files are exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanqc.registration import CompareConfig, PointCloud, compare, load_mesh, save_points
from scanqc.registration.transforms import apply

from .conftest import BUNNY
from .test_cli import scanqc

BUMP_AT = np.array([-0.0587, 0.1334, 0.0367])  # on bun045's side of the bunny, seen by bun000 too (metres)
HEIGHT, WIDTH = 0.002, 0.006  # a 2 mm Gaussian bump, sigma 6 mm


@pytest.fixture(scope="module")
def epochs(bunny, bunny_poses):
    """bun000 and bun045 in the bunny's world frame (bun.conf), as arrays."""
    return tuple(apply(bunny_poses[f"{n}.ply"], bunny(n).points) for n in ("bun000", "bun045"))


def _bumped(P: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P with the bump added along its outward normal at the point nearest BUMP_AT: (P', centre, normal)."""
    from scipy.spatial import cKDTree

    c = P[cKDTree(P).query(BUMP_AT)[1]]
    nb = P[cKDTree(P).query_ball_point(c, WIDTH)]
    n = np.linalg.eigh(np.cov((nb - nb.mean(0)).T))[1][:, 0]
    n = n if n @ (c - reference.mean(0)) > 0 else -n
    w = np.exp(-((P - c) ** 2).sum(1) / (2 * WIDTH**2))
    return P + HEIGHT * w[:, None] * n, c, n


def test_m3c2_two_scans_of_one_surface_show_no_change(epochs):
    A, B = epochs
    r = compare(A, B, config=CompareConfig(method="m3c2", orientation="outward"))
    assert r.ok, r.reason
    s = r.stats()
    noise = r.parameters["roughness_reference"]
    assert abs(s["p50"]) < noise / 2  # no offset between the epochs
    assert s["p95"] - s["p05"] < 8 * noise  # distances at the noise and registration level (0.4 mm of a 0.15 m part)
    assert r.significant_pct < 5.0  # LoD95: at most the 5 % a 95 % level lets through
    assert set(r.parameters["suggested"]) >= {"projection_scale", "normal_scales", "registration_error"}
    assert all(reg.area < 2e-4 for reg in r.regions)  # scattered along creases, none large


def test_m3c2_finds_a_bump_where_it_is_with_its_height(epochs):
    A, B = epochs
    B2, c, n = _bumped(B, A)
    base = compare(A, B, config=CompareConfig(method="m3c2", orientation="outward"))
    r = compare(A, B2, config=CompareConfig(method="m3c2", orientation="outward"))
    assert r.ok
    top = r.regions[0]
    assert top.area > 3 * max(reg.area for reg in r.regions[1:])
    assert np.linalg.norm(np.asarray(top.center) - c) < 0.002  # where it is
    assert abs(top.max - HEIGHT) < 0.05 * HEIGHT  # its height, signed along the outward normal
    assert top.mean > 0
    # the area where the bump exceeds the LoD: a disc of radius sigma * sqrt(2 ln(h / LoD))
    lod = float(np.nanmedian(r.lod))
    disc = np.pi * 2 * WIDTH**2 * np.log(HEIGHT / lod)
    assert 0.6 * disc < top.area < 1.6 * disc
    # nothing else: away from the bump, the same significant core points as without it
    away = np.linalg.norm(r.points - c, axis=1) > 4 * WIDTH
    assert abs(r.significant[away].mean() - base.significant[away].mean()) < 0.005


def test_m3c2_lod_follows_its_definition(epochs):
    A, B = epochs
    r = compare(A, B, config=CompareConfig(method="m3c2", registration_error=1e-4, normal_scales=(0.004, 0.008)))
    ok = (r.n1 >= 2) & (r.n2 >= 2)
    expect = 1.96 * (np.sqrt(r.s1[ok] ** 2 / r.n1[ok] + r.s2[ok] ** 2 / r.n2[ok]) + 1e-4)
    np.testing.assert_allclose(r.lod[ok], expect, rtol=1e-12)
    assert np.all(np.isnan(r.lod[~ok])) and not r.significant[~ok].any()
    assert np.array_equal(r.significant[ok], np.abs(r.distance[ok]) > r.lod[ok])
    assert r.parameters["registration_error"] == 1e-4 and "registration_error" not in r.parameters["suggested"]
    assert sum(r.parameters["normal_scale_chosen"].values()) == int(np.isfinite(r.normals[:, 0]).sum())


def test_cylinder_search_counts_every_point_once():
    from scanqc.registration.kernels import cylinder

    rng = np.random.default_rng(1)
    S = rng.random((20000, 3)) * [10, 10, 1.0]
    C = rng.random((300, 3)) * [10, 10, 1.0]
    N = rng.normal(size=(300, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    stats, count = cylinder.cylinders(cylinder.CellGrid(S, 0.4, octants=True), C, N, 0.4, 1.3, False)
    for i in range(len(C)):
        t = (S - C[i]) @ N[i]
        inside = (np.abs(t) <= 1.3) & (((S - C[i]) ** 2).sum(1) - t * t <= 0.16)
        assert count[i] == inside.sum()
        if inside.sum() > 1:
            assert abs(stats[i, 0] - t[inside].mean()) < 1e-12 and abs(stats[i, 1] - t[inside].std(ddof=1)) < 1e-12


def test_ball_normals_are_the_brute_force_planes_at_the_most_planar_radius():
    from scanqc.registration.kernels import cylinder

    rng = np.random.default_rng(2)
    xy = rng.random((20000, 2)) * 10
    S = np.c_[xy, 0.2 * np.sin(xy[:, 0]) + rng.normal(0, 0.01, len(xy))]  # a wavy, noisy surface
    C, radii = S[rng.choice(len(S), 200, replace=False)], [0.15, 0.3, 0.6]
    with pytest.raises(ValueError):
        cylinder.normals(cylinder.CellGrid(S, 0.6), C, radii)  # a grid without its eighths
    N, which, used = cylinder.normals(cylinder.CellGrid(S, 0.45, octants=True), C, radii)
    for i in range(len(C)):
        best = (np.inf, None, -1, 0)
        for k, r in enumerate(radii):
            Q = S[((S - C[i]) ** 2).sum(1) <= r * r]
            if len(Q) < 3:
                continue
            w, v = np.linalg.eigh(np.cov((Q - C[i]).T, bias=True))
            if w[0] / w.sum() < best[0]:
                best = (w[0] / w.sum(), v[:, 0], k, len(Q))
        assert which[i] == best[2] and used[i] == best[3]
        assert abs(abs(N[i] @ best[1]) - 1.0) < 1e-12


@pytest.mark.parametrize("cell", [0.5, 0.02])  # few cells; as many cells as points (the table grows, remapped)
def test_cell_grid_holds_every_point_once_in_its_cell_and_cells_in_order(cell):
    from scanqc.registration.kernels import cells

    rng = np.random.default_rng(3)
    P = np.r_[rng.random((30000, 3)) * [10, 10, 0.5], np.repeat(rng.random((50, 3)), 40, axis=0)]  # runs of repeats
    g = cells.CellGrid(P, cell)
    assert np.array_equal(np.sort(g.order), np.arange(len(P))) and np.array_equal(g.points, P[g.order])
    occupied = np.flatnonzero(g.keys >= 0)
    assert g.count[occupied].sum() == len(P) and np.all(g.count[occupied] > 0)
    by_start = occupied[np.argsort(g.first[occupied])]
    assert np.all(np.diff(g.keys[by_start]) > 0)  # the cells laid out in (x, y, z) order
    ijk = np.floor((P - g.lo) / g.h).astype(np.int64)
    for s in by_start[:: max(1, len(by_start) // 300)]:
        rows = g.order[g.first[s] : g.first[s] + g.count[s]]
        assert np.all(np.diff(rows) > 0)  # each cell's rows in their input order
        assert np.all((ijk[rows, 0] << 42 | ijk[rows, 1] << 21 | ijk[rows, 2]) == g.keys[s])
    Q = np.r_[rng.random((2000, 3)) * [10, 10, 0.5], [[30.0, 30.0, 0.2]]]  # one query outside every cell
    order, S = cells.in_grid_order(g, Q)
    assert np.array_equal(np.sort(order), np.arange(len(Q))) and np.array_equal(S, Q[order]) and order[-1] == len(Q) - 1
    from scipy.spatial import cKDTree

    d2, idx = cells.nearest(
        g, S, rings=100
    )  # the far query is beyond 100 cells of 0.02 (left to the caller), not of 0.5
    found = np.isfinite(d2)
    assert found[:-1].all() and found[-1] == (cell == 0.5)
    np.testing.assert_allclose(np.sqrt(d2[found]), cKDTree(P).query(S[found])[0], rtol=0, atol=1e-15)
    assert np.all(idx[~found] == -1)


def test_core_points_sorted_into_the_reference_s_grid_are_a_grid_of_their_own(epochs):
    """The core points' grid on the reference's table (no table of their own) holds each core point in its cell,
    and its nearest-other distances are the KD-tree's, value for value; a core point in no cell of it: none."""
    from scipy.spatial import cKDTree

    from scanqc.registration.cloud.preprocess import measure_spacing
    from scanqc.registration.kernels import cells
    from scanqc.registration.kernels.spacing import grid_nearest_other_distances

    R = epochs[0]
    g = cells.CellGrid(R, 0.0064, octants=True)
    core = R[::4]
    order, own = cells.sorted_into(g, core)
    assert own is not None and np.array_equal(order, cells.in_grid_order(g, core)[0])
    assert np.array_equal(own.points, core[order]) and own.count.sum() == len(core)
    mine = cells.CellGrid(core, 0.0064)
    assert measure_spacing(core, sample=1000, grid=own) == measure_spacing(core, sample=1000, grid=mine)
    q = np.arange(0, len(core), 7)
    want = cKDTree(core).query(core[q], k=2)[0][:, 1]
    assert np.array_equal(grid_nearest_other_distances(own, core, q), want)
    assert cells.sorted_into(g, np.r_[core, [[9.0, 9.0, 9.0]]])[1] is None


@pytest.mark.parametrize("scale", [0.0032, 0.02])  # cells of 4 radii; a wide cylinder: cells of 20 spacings
def test_m3c2_s_grids_measure_the_spacings_and_take_their_cells_from_them(epochs, scale):
    """With every scale given the spacings come from the search grids (exact nearest neighbours): the values the
    sweep gives, the cells those spacings ask for (rebuilt finer where a cylinder would hold hundreds of points),
    said in the result."""
    from scanqc.registration.cloud.preprocess import measure_spacing
    from scanqc.registration.inspection import m3c2

    R, C = epochs
    gR, gC, (sR, sC) = m3c2.epoch_grids(R, C, scale)
    assert (sR, sC) == (measure_spacing(R, sample=1000), measure_spacing(C, sample=1000))
    assert gR.h == gC.h == m3c2.cylinder_cell(scale / 2, max(sR, sC))
    assert (gR.h < 2 * scale) == (scale == 0.02)
    cfg = CompareConfig(projection_scale=scale, normal_scales=(2 * scale,), max_depth=2 * scale, registration_error=0.0)
    p = compare(R, C, core_points=R[::40], config=cfg).parameters
    assert (p["spacing_reference"], p["spacing_compared"]) == (sR, sC)


def test_absurd_scales_are_refused_when_every_scale_is_given(epochs):
    """The spacings then come from the grids: a cylinder a metre wide (one cell holds the whole bunny) is still
    refused by name, as is one so thin that its grid would need more cells than a key holds."""
    from scanqc.registration.errors import ParameterError

    R, C = epochs
    for scale, words in ((2.0, "would hold some"), (1e-9, "too small"), (1e-300, "too small")):  # (1e-300: past int64)
        cfg = CompareConfig(projection_scale=scale, normal_scales=(0.0064,), max_depth=0.008, registration_error=0.0)
        with pytest.raises(ParameterError, match="projection_scale") as e:
            compare(R, C, core_points=R[::40], config=cfg)
        assert words in str(e.value)


def test_a_core_spacing_too_fine_for_the_extent_is_refused_by_name(epochs):
    """Core points thinned at 1e-9 (1e8 cubes along an axis: more than a key holds) or 1e-300 (past int64, where a
    cast would wrap to negative and pass): a ParameterError naming core_spacing, not points from garbage keys."""
    from scanqc.registration.errors import ParameterError

    R, C = epochs
    for spacing in (1e-9, 1e-300):
        cfg = CompareConfig(
            projection_scale=0.0032,
            normal_scales=(0.0064,),
            max_depth=0.008,
            registration_error=0.0,
            core_spacing=spacing,
        )
        with pytest.raises(ParameterError, match="core_spacing .* too small"):
            compare(R, C, config=cfg)


def test_the_grid_s_one_pass_and_two_pass_sorts_lay_the_points_out_alike():
    from scanqc.registration.kernels import cellsort

    rng = np.random.default_rng(4)
    n = cellsort.ONE_PASS + 12345
    P, cid = rng.random((n, 3)), rng.integers(0, 9000, n)
    cid[:5000] = 17  # (a long run in one cell: its rows stay in input order)
    two, one = cellsort._sort(P, cid, 9000, 2), cellsort._sort_one_pass(P, cid, 9000)
    assert all(np.array_equal(a, b) for a, b in zip(two, one, strict=True))


def test_a_grid_with_octants_holds_each_cell_s_points_by_its_eighths():
    from scanqc.registration.kernels import cells

    rng = np.random.default_rng(5)
    P = np.r_[rng.random((20000, 3)) * [4, 4, 0.5], [[4.0, 4.0, 0.5]]]  # the far corner: on the last cells' faces
    g = cells.CellGrid(P, 0.5, octants=True)
    assert np.array_equal(np.sort(g.order), np.arange(len(P))) and np.array_equal(g.points, P[g.order])
    u = (P - g.lo) / g.h
    ijk = np.minimum(np.floor(u).astype(np.int64), g.dims - 1)
    bits = np.clip(np.floor(2 * u).astype(np.int64) - 2 * ijk, 0, 1)
    occupied = np.flatnonzero(g.keys >= 0)
    assert g.count[occupied].sum() == len(P)
    for s in occupied:
        o = g.octs[s]
        assert o[0] == g.first[s] and o[8] == g.first[s] + g.count[s] and np.all(np.diff(o) >= 0)
        for k in range(8):
            rows = g.order[o[k] : o[k + 1]]
            assert np.all((ijk[rows, 0] << 42 | ijk[rows, 1] << 21 | ijk[rows, 2]) == g.keys[s])
            assert np.all(bits[rows] == [(k >> 2) & 1, (k >> 1) & 1, k & 1])
            lo = g.lo + (2 * ijk[rows] + bits[rows]) * (g.h / 2)  # each point inside its eighth's box
            assert np.all((P[rows] >= lo - 1e-12) & (P[rows] <= lo + g.h / 2 + 1e-12))


def test_c2c_is_the_exact_nearest_neighbour_and_a_local_plane_takes_the_sampling_out(epochs):
    from scipy.spatial import cKDTree

    A, B = epochs
    r = compare(A, B, config=CompareConfig(method="c2c"))
    np.testing.assert_allclose(r.distance, cKDTree(A).query(B)[0], rtol=0, atol=1e-15)
    # points 0.1 mm above a plane sampled every 1 mm: nearest point ~0.5 mm away, the local plane 0.1 mm
    g = np.stack(np.meshgrid(np.arange(60.0), np.arange(60.0)), -1).reshape(-1, 2) * 1e-3
    ref = np.c_[g, np.zeros(len(g))]
    q = np.c_[np.random.default_rng(0).uniform(0.01, 0.05, (500, 2)), np.full(500, 1e-4)]
    for model in ("plane", "quadric"):
        d = compare(ref, q, config=CompareConfig(method="c2c", local_model=model)).distance
        np.testing.assert_allclose(d, 1e-4, atol=1e-12)
    assert np.median(compare(ref, q, config=CompareConfig(method="c2c")).distance) > 2e-4


def test_c2m_is_the_inspection_distance(epochs):
    from scanqc.registration.inspection.deviation import Surface

    mesh = load_mesh(BUNNY / "reconstruction" / "bun_zipper_res2.ply")
    A, _ = epochs
    r = compare(mesh, A, config=CompareConfig(method="c2m", threshold=0.002))
    assert r.ok
    np.testing.assert_array_equal(r.distance, Surface(mesh).signed_distance(A, closest=False).signed)
    assert abs(r.stats()["p50"]) < 5e-4


def test_epochs_that_do_not_overlap_give_no_distances(epochs):
    A, B = epochs
    for method in ("m3c2", "c2c"):
        r = compare(A, B + [1.0, 0, 0], config=CompareConfig(method=method))
        assert r.status == "failed" and r.problems[0].code == "no_overlap"
        assert len(r.distance) == 0 and r.stats() is None


def test_stable_alignment_recovers_a_moved_epoch_with_a_bump(epochs):
    from scanqc.registration.transforms import pose_error

    A, B = epochs
    B2, c, _ = _bumped(B, A)
    ang = np.deg2rad(3.0)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]]
    T[:3, 3] = [0.004, -0.002, 0.001]
    r = compare(A, apply(T, B2), config=CompareConfig(method="m3c2", align="stable", orientation="outward"))
    assert r.ok, r.reason
    rot, trans = pose_error(r.T_reference_compared @ T, np.eye(4))
    assert rot < 0.1 and trans < 2e-4
    assert np.linalg.norm(np.asarray(r.regions[0].center) - c) < 0.003
    assert r.alignment["stable_share"] < 1.0


@pytest.fixture(scope="module")
def world_files(epochs, tmp_path_factory):
    d = tmp_path_factory.mktemp("epochs")
    A, B = epochs
    B2, _, _ = _bumped(B, A)
    for name, P in (("ref.ply", A), ("cmp.ply", B), ("bump.ply", B2), ("far.ply", B + [1.0, 0, 0])):
        save_points(d / name, PointCloud(P))
    return d


def test_cli_writes_the_contract(world_files, tmp_path):
    out = tmp_path / "m3c2"
    p = scanqc(
        "compare", world_files / "ref.ply", world_files / "bump.ply", "--out", out, "--json", "--orientation", "outward"
    )
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert {"status", "method", "parameters", "stats", "significant_pct", "regions", "files"} <= set(s)
    head = (out / "compare.csv").read_text().splitlines()
    assert head[0] == "x,y,z,distance,lod,significant,n1,n2,s1,s2"
    assert len(head) - 1 == s["parameters"]["n_core"]
    assert json.loads((out / "summary.json").read_text())["regions"][0]["max"] == pytest.approx(HEIGHT, rel=0.05)
    assert (out / "report.pdf").read_bytes().startswith(b"%PDF") and "level of detection" in (
        out / "report.html"
    ).read_text()
    from scanqc.registration import load_points

    assert len(load_points(out / "compare.ply")) == s["parameters"]["n_core"]
    p = scanqc(
        "compare",
        world_files / "ref.ply",
        world_files / "cmp.ply",
        "--out",
        tmp_path / "c2c",
        "--method",
        "c2c",
        "--json",
    )
    assert p.returncode == 0 and (tmp_path / "c2c" / "compare.csv").read_text().startswith("x,y,z,distance\n")


def test_cli_refusals(world_files, tmp_path):
    p = scanqc("compare", world_files / "ref.ply", world_files / "far.ply", "--out", tmp_path / "far", "--json")
    assert p.returncode == 1
    s = json.loads(p.stdout)
    assert s["status"] == "failed" and s["problems"][0]["code"] == "no_overlap" and s["stats"] is None
    assert not (tmp_path / "far" / "compare.csv").exists()
    bad = [
        (["--projection-scale", "-1"], "projection_scale"),
        (["--method", "m3c2", "--max-depth", "nan"], "max_depth"),
        (["--method", "c2m"], "mesh"),
        (["--method", "m3c2", "--local-model", "plane"], "local_model"),
        (["--projection-scale", "1e6"], "projection_scale"),
        (["--normal-scale", "0.004", "--normal-scale", "50"], "normal_scale"),
        (["--max-depth", "1e9"], "max_depth"),
        (["--core-points", "missing.xyz"], "missing.xyz"),
    ]
    for args, word in bad:
        p = scanqc("compare", world_files / "ref.ply", world_files / "cmp.ply", "--out", tmp_path / "x", *args)
        assert p.returncode == 2 and word in p.stderr, (args, p.stderr)
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nend_header\n1\n")
    p = scanqc("compare", junk, world_files / "cmp.ply", "--out", tmp_path / "y")
    assert p.returncode == 2 and "junk.ply" in p.stderr
