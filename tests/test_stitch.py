"""Multi-scan stitching on the real Stanford scans (all ten bunny views, three dragon views) with
known answers (.conf poses), fusion against Stanford's zippered reconstruction, failure paths,
and the parts (pose graph, multi-view ICP, depth images, TSDF) on synthetic data with exact answers."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import Mesh, ParameterError, PointCloud, load_mesh, load_points
from scanqc.registration.cloud.preprocess import make_level
from scanqc.registration.config import StitchConfig
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.mesh.fusion import depth_image, estimate_viewpoint, known_viewpoint, tsdf_fuse
from scanqc.registration.multiview import stitch, stitch_files
from scanqc.registration.multiview.refine import multiview_refine
from scanqc.registration.transforms import (
    apply,
    exp_se3,
    invert,
    make_transform,
    pose_error,
    random_rotation,
    read_stanford_conf,
)

from .conftest import BUNNY, SAMPLES

pytestmark = pytest.mark.slow  # ten bunny scans and the dragon stitched and fused

DRAGON = SAMPLES / "dragon"
BUNNY_SCANS = ["bun000", "bun045", "bun090", "bun180", "bun270", "bun315", "chin", "ear_back", "top2", "top3"]
DRAGON_SCANS = ["dragonStandRight_0", "dragonStandRight_24", "dragonStandRight_48"]


def _moved_set(folder: Path, conf: str, names: list[str], seed: int):
    """The scans, each moved by a seeded random rigid motion, in a shuffled order; the truth
    T_world_scan relative to the first scan of that order, and each moved scan's centroid."""
    gt = read_stanford_conf(str(folder / conf))
    rng = np.random.default_rng(seed)
    order = [names[k] for k in rng.permutation(len(names))]
    clouds, truth, centre = [], {}, {}
    for nm in order:
        P = load_points(folder / f"{nm}.ply").points
        c = P.mean(0)
        M = (
            make_transform(None, c + rng.uniform(-0.1, 0.1, 3))
            @ make_transform(random_rotation(rng))
            @ make_transform(None, -c)
        )
        clouds.append(PointCloud(apply(M, P), name=f"{nm}.ply"))
        truth[f"{nm}.ply"] = gt[f"{nm}.ply"] @ invert(M)
        centre[f"{nm}.ply"] = clouds[-1].points.mean(0)
    first = f"{order[0]}.ply"
    rel = {k: invert(truth[first]) @ T for k, T in truth.items()}
    return clouds, rel, centre, truth[first]


def _errors(poses, rel, centre):
    """(rotation deg, translation at the scan's centroid) per scan."""
    out = {}
    for k, T in rel.items():
        rot, _ = pose_error(poses[k], T)
        c = centre[k][None]
        out[k] = (rot, float(np.linalg.norm(apply(poses[k], c) - apply(T, c))))
    return out


@pytest.fixture(scope="module")
def bunny_ten():
    clouds, rel, centre, T_conf_world = _moved_set(BUNNY, "bun.conf", BUNNY_SCANS, seed=7)
    result = stitch(clouds, config=StitchConfig(fusion="tsdf"), seed=0)
    return clouds, rel, centre, T_conf_world, result


def test_all_ten_bunny_scans_placed_within_1deg_1mm(bunny_ten):
    clouds, rel, centre, _, r = bunny_ten
    assert r.status == "ok", r.reason
    assert r.world == clouds[0].name
    assert np.allclose(r.poses[clouds[0].name], np.eye(4), atol=1e-12)
    errs = _errors(r.poses, rel, centre)
    assert set(errs) == {f"{n}.ply" for n in BUNNY_SCANS}  # bun180, chin, ear_back, top2, top3 included
    bad = {k: (round(a, 3), round(1000 * b, 3)) for k, (a, b) in errs.items() if not (a < 1.0 and b < 0.001)}
    assert not bad, f"scans off by (deg, mm): {bad}"


def test_bunny_graph_reports_every_edge_and_stays_consistent(bunny_ten):
    _, _, _, _, r = bunny_ten
    kept = [e for e in r.edges if e.status == "kept"]
    assert kept and all(e.reason for e in r.edges)
    # bun180 (the back) does not overlap bun000 (the front); it is placed through other views
    assert not any({e.source, e.target} == {"bun000.ply", "bun180.ply"} and e.kind == "overlap" for e in r.edges)
    for e in kept:
        assert e.final_fitness is not None and e.final_plane_rmse_ratio < 0.4, e
    for e in r.edges:
        if e.status == "rejected":
            assert "graph" in e.reason or "cycle" in e.reason or "finest" in e.reason
    assert r.multiview is not None and r.multiview.rmse_after <= r.multiview.rmse_before * 1.01
    d = r.to_dict()
    json.dumps(d, allow_nan=False)
    assert set(d["poses"]) == {f"{n}.ply" for n in BUNNY_SCANS}
    assert d["timings"]["total_s"] > 0 and "pairs_s" in d["timings"]
    assert any("estimated from their normals" in w for w in d["diagnostics"]["warnings"])


def test_fused_bunny_matches_the_zippered_reconstruction(bunny_ten):
    _, _, _, T_conf_world, r = bunny_ten
    assert r.mesh is not None and len(r.mesh.faces) > 10_000
    zipper = load_mesh(BUNNY / "reconstruction" / "bun_zipper.ply")
    ours = Mesh(apply(T_conf_world, r.mesh.vertices), r.mesh.faces)
    fwd = Surface(zipper).signed_distance(ours.vertices).distance
    back = Surface(ours).signed_distance(zipper.vertices).distance
    assert fwd.mean() < 0.0005, f"fused mesh lies {1000 * fwd.mean():.3f} mm (mean) from bun_zipper"
    assert np.median(back) < 0.001, f"zipper surface is {1000 * np.median(back):.3f} mm (median) from ours"
    # the merged cloud: every placed point, once per voxel
    assert r.merged_points is not None and 100_000 < len(r.merged_points) < 400_000
    assert r.merged_normals.shape == r.merged_points.shape


def test_three_dragon_scans_within_1deg_2mm():
    clouds, rel, centre, _ = _moved_set(DRAGON, "dragonStandRight.conf", DRAGON_SCANS, seed=3)
    r = stitch(clouds, config=StitchConfig(fusion="none"), seed=0)
    assert r.status == "ok", r.reason
    errs = _errors(r.poses, rel, centre)
    bad = {k: (round(a, 3), round(1000 * b, 3)) for k, (a, b) in errs.items() if not (a < 1.0 and b < 0.002)}
    assert not bad, f"scans off by (deg, mm): {bad}"


@pytest.fixture(scope="module")
def broken_set(tmp_path_factory):
    d = tmp_path_factory.mktemp("broken")
    corrupt = d / "corrupt.ply"
    corrupt.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nend_header\n\x00\x01"
    )
    paths = [
        BUNNY / "bun000.ply",
        BUNNY / "bun045.ply",
        DRAGON / "dragonStandRight_0.ply",
        BUNNY / "bun045.ply",
        d / "missing.ply",
        corrupt,
        BUNNY / "bun315.ply",
    ]
    return paths, stitch_files([str(p) for p in paths], config=StitchConfig(fusion="none"), seed=0)


def test_failure_paths_are_reported_and_the_rest_is_stitched(broken_set, bunny_gt):
    _, r = broken_set
    by = {s.name: s for s in r.scans}
    assert r.status == "partial"
    assert (
        by["dragonStandRight_0.ply"].status == "unplaced"
        and "no trusted overlap" in by["dragonStandRight_0.ply"].reason
    )
    assert by["bun045.ply#2"].status == "duplicate" and "bun045.ply" in by["bun045.ply#2"].reason
    assert by["missing.ply"].status == "unreadable" and "does not exist" in by["missing.ply"].reason
    assert by["corrupt.ply"].status == "unreadable" and "truncated" in by["corrupt.ply"].reason
    assert set(r.poses) == {"bun000.ply", "bun045.ply", "bun315.ply"}
    for nm in ("bun045", "bun315"):
        rot, tr = pose_error(r.poses[f"{nm}.ply"], bunny_gt(nm, "bun000"))
        assert rot < 1.0 and tr < 0.002, (nm, rot, tr)
    assert "left out" in r.reason and "dragonStandRight_0.ply" in r.reason
    assert [s.name for s in r.scans][:3] == ["bun000.ply", "bun045.ply", "dragonStandRight_0.ply"]  # input order


def test_first_scan_that_overlaps_nothing_hands_the_world_frame_on():
    paths = [DRAGON / "dragonStandRight_0.ply", BUNNY / "bun000.ply", BUNNY / "bun045.ply"]
    r = stitch_files([str(p) for p in paths], config=StitchConfig(fusion="none"), seed=0)
    assert r.status == "partial" and r.world == "bun000.ply"
    assert np.allclose(r.poses["bun000.ply"], np.eye(4))
    assert any("world frame is bun000.ply" in w for w in r.diagnostics["warnings"])


def test_scans_that_do_not_overlap_fail_without_a_pose(bunny):
    r = stitch([bunny("bun000"), bunny("bun180")], names=["front", "back"], config=StitchConfig(fusion="none"))
    assert r.status == "failed" and r.poses == {}
    assert {s.status for s in r.scans} == {"unplaced"}


def test_fewer_than_two_usable_scans_fail(bunny):
    r = stitch([bunny("bun000"), bunny("bun000")], names=["a", "b"], config=StitchConfig(fusion="none"))
    assert r.status == "failed" and "at least two" in r.reason
    assert [s.status for s in r.scans if s.name == "b"] == ["duplicate"]
    with pytest.raises(ParameterError):
        stitch_files([])


def test_same_seed_same_poses_and_poisson_fusion(bunny):
    clouds = [bunny(n) for n in ("bun000", "bun045", "bun315")]
    a = stitch(clouds, names=["a", "b", "c"], config=StitchConfig(fusion="poisson"), seed=4)
    b = stitch(clouds, names=["a", "b", "c"], config=StitchConfig(fusion="none"), seed=4)
    for k in a.poses:
        assert np.allclose(a.poses[k], b.poses[k], atol=1e-6)
    assert a.mesh is not None and a.mesh.name == "poisson"
    zipper = load_mesh(BUNNY / "reconstruction" / "bun_zipper.ply")
    d = Surface(zipper).signed_distance(a.mesh.vertices).distance
    assert np.median(d) < 0.001  # Poisson closes the unseen back, so only the median is tight


@pytest.mark.parametrize(
    "kw",
    [
        {"fusion": "marching"},
        {"candidates_per_scan": 0},
        {"min_pair_overlap": 0.0},
        {"fusion_voxel": -1.0},
        {"max_edge_rotation_deg": float("nan")},
        {"align": "fast"},
    ],
)
def test_bad_stitch_parameters_are_refused(kw):
    with pytest.raises(ParameterError):
        StitchConfig(**kw)


# ----------------------------------------------------------------------------- parts, exact answers
def test_multiview_icp_recovers_perturbed_poses(rng):
    """Three overlapping patches of one smooth, asymmetric surface, two of them nudged: the joint
    solve puts them back (reference fixed)."""
    u, v = rng.uniform(-1, 1, (2, 30000))
    z = 0.3 * np.sin(2 * u) * np.cos(1.5 * v) + 0.1 * u * v
    P = np.c_[u, v, z]
    parts = [P[(u < 0.4)], P[(u > -0.4) & (v < 0.5)], P[(u > -0.4) & (v > -0.5)]]
    start = [
        np.eye(4),
        exp_se3([0.01, -0.02, 0.015, 0.01, 0.005, -0.01]),
        exp_se3([-0.015, 0.01, 0.02, -0.01, 0.01, 0.008]),
    ]
    # a scan posed at T_world_scan = start[k] has points inv(start[k]) p in its own frame
    levels = [
        make_level(apply(invert(start[k]), parts[k]), 0.02, normal_radius_factor=None, spacing=0.01) for k in range(3)
    ]
    poses, rep = multiview_refine(
        levels, [np.eye(4)] * 3, [(0, 1), (0, 2), (1, 2)], reference=0, distance=0.04, iterations=30
    )
    for k in (1, 2):  # from 1.5 deg / 0.015 off to a few hundredths of the 0.02 voxel
        rot, tr = pose_error(poses[k], start[k])
        assert rot < 0.05 and tr < 0.0006, (k, rot, tr)
    assert rep.rmse_after < rep.rmse_before


def test_depth_image_and_viewpoint_of_a_plane():
    g = np.stack(np.meshgrid(np.linspace(0, 1, 101), np.linspace(0, 1, 101)), -1).reshape(-1, 2)
    P = np.c_[g, np.full(len(g), 2.0)]
    N = np.tile([0, 0, 1.0], (len(P), 1))
    view = estimate_viewpoint(P, N)
    assert view.estimated and view.agreement == 1.0 and np.allclose(view.direction, [0, 0, -1])
    img = depth_image(P, view, 0.01)
    assert img.valid > 0.8  # the plane fills its image
    z = img.depth[img.depth > 0]
    assert np.allclose(z, np.linalg.norm(view.origin - P.mean(0)), atol=1e-9)  # a fronto-parallel plane


def test_tsdf_of_a_sphere_seen_from_six_sides(rng):
    d = rng.normal(size=(60000, 3))
    S = d / np.linalg.norm(d, axis=1, keepdims=True)  # unit sphere
    views, scans = [], []
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        part = S[S @ axis > 0.2]
        scans.append(part)
        views.append(estimate_viewpoint(part, part))  # outward normals of a sphere = the points
    mesh, images, voxel = tsdf_fuse(scans, views, voxel=0.03, pixel=0.015)
    r = np.linalg.norm(mesh.vertices, axis=1)
    # within a third of a voxel on average; the worst vertices sit where views graze the sphere
    assert abs(np.mean(r) - 1.0) < 0.01 and np.percentile(np.abs(r - 1.0), 95) < 0.02 and np.max(np.abs(r - 1.0)) < 0.05
    assert len(images) == 6 and voxel <= 0.0301


def test_sensor_inside_the_scene_is_fused_on_six_cube_faces(rng, tmp_path):
    """A LiDAR-like scan of a 4 x 4 x 3 room around its sensor; the PCD's VIEWPOINT is the sensor."""
    walls = []
    half = np.array([2.0, 2.0, 1.5])
    for ax in range(3):
        for sign in (-1, 1):
            q = rng.uniform(-1, 1, (30000, 3)) * half
            q[:, ax] = sign * half[ax]
            walls.append(q)
    P = np.vstack(walls) + [10.0, 20.0, 1.0]
    path = tmp_path / "room.pcd"
    header = f"VERSION .7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {len(P)}\nHEIGHT 1\n"
    path.write_text(
        header
        + f"VIEWPOINT 10 20 1 1 0 0 0\nPOINTS {len(P)}\nDATA ascii\n"
        + "\n".join(" ".join(f"{v:.9g}" for v in r) for r in P)
    )
    cloud = load_points(path)
    assert cloud.meta["viewpoint"] == [10.0, 20.0, 1.0] and np.allclose(cloud.points, P, atol=1e-6)
    view = known_viewpoint(cloud.points, cloud.meta["viewpoint"])
    mesh, images, _ = tsdf_fuse([cloud.points], [view], voxel=0.05, pixel=0.03)
    assert len(images) == 6
    d = np.min(np.abs(np.abs(mesh.vertices - [10.0, 20.0, 1.0]) - half), axis=1)
    assert d.mean() < 0.01 and np.percentile(d, 95) < 0.025


# ----------------------------------------------------------------------------- CLI contract
def _cli(*args, cwd=None):
    exe = Path(sys.executable).with_name("scanqc")
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_cli_stitch_writes_outputs_and_one_json_object(tmp_path):
    out = tmp_path / "out"
    p = _cli(
        "stitch",
        BUNNY / "bun000.ply",
        BUNNY / "bun045.ply",
        BUNNY / "bun315.ply",
        tmp_path / "nope.ply",
        "--out",
        out,
        "--json",
        "-q",
    )
    assert p.returncode == 1, p.stderr  # one file left out
    d = json.loads(p.stdout)
    assert d["status"] == "partial" and set(d["poses"]) == {"bun000.ply", "bun045.ply", "bun315.ply"}
    assert d["mesh"] == str(out / "fused.ply") and Path(d["mesh"]).stat().st_size > 10_000
    assert "unreadable: nope.ply" in p.stderr
    poses = json.loads((out / "poses.json").read_text())
    assert poses["world"] == "bun000.ply" and np.allclose(poses["poses"]["bun000.ply"], np.eye(4))
    assert "nope.ply" in poses["unplaced"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["edges"] and summary["config"]["fusion"] == "tsdf"
    merged = load_points(out / "merged.ply")
    assert len(merged) > 50_000 and merged.normals is not None
    fused = load_mesh(out / "fused.ply")
    assert len(fused.faces) > 10_000


def test_cli_stitch_exit_codes(tmp_path):
    ok = _cli("stitch", BUNNY / "bun000.ply", BUNNY / "bun045.ply", "--out", tmp_path / "a", "--fuse", "none", "-q")
    assert ok.returncode == 0, ok.stderr
    assert "OK:" in ok.stdout and not (tmp_path / "a" / "fused.ply").exists()
    one = _cli("stitch", BUNNY / "bun000.ply", "--out", tmp_path / "b")
    assert one.returncode == 2 and "at least two" in one.stderr and "Traceback" not in one.stderr
    none = _cli("stitch", tmp_path / "x.ply", tmp_path / "y.ply", "--out", tmp_path / "c")
    assert none.returncode == 2 and "no scan could be read" in none.stderr
    fused_bad = _cli("stitch", BUNNY / "bun000.ply", BUNNY / "bun045.ply", "--out", tmp_path / "d", "--fuse", "cubes")
    assert fused_bad.returncode == 2
    (tmp_path / "file").write_text("x")
    notdir = _cli("stitch", BUNNY / "bun000.ply", BUNNY / "bun045.ply", "--out", tmp_path / "file")
    assert notdir.returncode == 2 and "not a folder" in notdir.stderr
    apart = _cli("stitch", BUNNY / "bun000.ply", BUNNY / "bun180.ply", "--out", tmp_path / "e", "--json", "-q")
    assert apart.returncode == 1 and json.loads(apart.stdout)["status"] == "failed"
