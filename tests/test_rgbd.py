"""`scanqc rgbd`: an RGB-D sequence to camera poses and a coloured mesh (Redwood and TUM layouts)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration.transforms import invert, pose_error

from .test_cli import scanqc
from .test_family import TUM, tum_pose

REDWOOD = Path(__file__).resolve().parents[1] / "samples" / "rgbd" / "redwood_livingroom1"


def read_log(path: Path) -> list[np.ndarray]:
    rows = [line for line in path.read_text().splitlines() if line.strip()]
    return [np.array([[float(v) for v in rows[i + 1 + k].split()] for k in range(4)]) for i in range(0, len(rows), 5)]


@pytest.fixture(scope="module")
def redwood(tmp_path_factory):
    out = tmp_path_factory.mktemp("redwood")
    p = scanqc("rgbd", REDWOOD, "--out", out, "--json", "-q")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout), out


def test_redwood_poses_within_1_deg_1_cm_of_the_trajectory(redwood):
    out, folder = redwood
    gt = read_log(REDWOOD / "trajectory.log")
    gt = [invert(gt[0]) @ g for g in gt]
    assert np.allclose(out["poses"][0], np.eye(4)) and len(out["poses"]) == 5
    for k, (T, G) in enumerate(zip(out["poses"], gt)):
        rot, trans = pose_error(np.asarray(T), G)
        assert rot < 1.0 and trans < 0.01, (k, rot, trans)
    again = read_log(folder / "trajectory.log")  # Open3D's .log, the same poses
    assert all(np.allclose(a, b, atol=1e-9) for a, b in zip(again, out["poses"]))


def test_redwood_mesh_is_coloured(redwood):
    import trimesh

    out, folder = redwood
    m = trimesh.load(folder / "fused.ply", process=False)
    assert len(m.faces) == out["mesh"]["triangles"] > 10_000
    c = np.asarray(m.visual.vertex_colors)[:, :3].astype(float)
    assert c.std(axis=0).min() > 10  # the scene's colours, not one flat grey
    ext = np.ptp(m.vertices, axis=0)
    assert 1.0 < ext.max() < 6.0  # a living room, in metres


def test_tum_layout_with_mocap_poses(tmp_path):
    """Frames B and C of samples/rgbd/tum_pairs laid out as TUM does (rgb.txt, depth.txt)."""
    for d in ("rgb", "depth"):
        (tmp_path / d).mkdir()
    for k, t in (("B", 1.0), ("C", 2.0)):
        shutil.copy(TUM / f"{k}_rgb.png", tmp_path / "rgb" / f"{t:.6f}.png")
        shutil.copy(TUM / f"{k}_depth.png", tmp_path / "depth" / f"{t:.6f}.png")
    (tmp_path / "rgb.txt").write_text("# timestamp filename\n1.000000 rgb/1.000000.png\n2.000000 rgb/2.000000.png\n")
    (tmp_path / "depth.txt").write_text(
        "# timestamp filename\n1.000000 depth/1.000000.png\n2.000000 depth/2.000000.png\n"
    )
    p = scanqc("rgbd", tmp_path, "--out", tmp_path / "out", "--json", "-q")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["layout"] == "tum" and out["depth_scale"] == 5000
    G = invert(tum_pose(TUM / "B_pose.txt")) @ tum_pose(TUM / "C_pose.txt")
    rot, trans = pose_error(np.asarray(out["poses"][1]), G)
    assert rot < 0.8 and trans < 0.02, (rot, trans)


def test_not_a_sequence_is_exit_2(tmp_path):
    p = scanqc("rgbd", tmp_path, "--out", tmp_path / "out", "--json", "-q")
    assert p.returncode == 2 and "depth" in p.stderr and "Traceback" not in p.stderr
    p = scanqc("rgbd", REDWOOD, "--out", tmp_path / "o2", "--voxel", "-1", "-q")
    assert p.returncode == 2 and "voxel" in p.stderr


def test_stitch_with_colored_icp_places_the_coloured_frames():
    """The Redwood frames as five coloured scans: `stitch` with --method colored places them all, each within
    1 deg / 1 cm of the trajectory (the stitch's own checks and multi-view refinement on top)."""
    from dataclasses import replace

    from scanqc.registration import StitchConfig, stitch
    from scanqc.registration.io.rgbd import read_frame
    from scanqc.registration.rgbd.reconstruct import find_sequence

    seq = find_sequence(REDWOOD)
    clouds = [read_frame(f.color, f.depth, seq.K, depth_scale=seq.depth_scale, stride=4) for f in seq.frames]
    clouds = [replace(c, name=f"f{k}") for k, c in enumerate(clouds)]
    base = StitchConfig()
    r = stitch(clouds, config=replace(base, align=replace(base.align, method="colored"), fusion="none"))
    assert all(s.status == "placed" for s in r.scans), [(s.name, s.status, s.reason) for s in r.scans]
    gt = read_log(REDWOOD / "trajectory.log")
    for k in range(1, 5):
        rot, trans = pose_error(r.poses[f"f{k}"], invert(gt[0]) @ gt[k])
        assert rot < 1.0 and trans < 0.01, (k, rot, trans)


def test_loop_closures_join_the_pose_graph_and_keep_the_poses():
    """Every Redwood frame a keyframe: the non-adjacent ones register from scratch (six loop closures), the
    pose graph is optimised over them, and every pose stays within 1 deg / 1 cm of the trajectory."""
    from scanqc.registration.rgbd.reconstruct import find_sequence, reconstruct

    r = reconstruct(find_sequence(REDWOOD), keyframe_every=1)
    assert r.keyframes == (0, 1, 2, 3, 4) and len(r.loops) >= 3 and not r.left_out
    assert all(b - a >= 2 for a, b in r.loops)
    gt = read_log(REDWOOD / "trajectory.log")
    for k, T in enumerate(r.poses):
        rot, trans = pose_error(T, invert(gt[0]) @ gt[k])
        assert rot < 1.0 and trans < 0.01, (k, rot, trans)
