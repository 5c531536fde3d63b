"""Scanner formats on real scans: LAS/LAZ, E57 (several scans with poses) and PTX, far from the
origin; and the bad files a scanner's export can leave (truncated, lying, empty)."""

import json
import struct

import numpy as np
import pytest

from scanqc.registration import InputError, PointCloud, load, load_points, save_points
from scanqc.registration.io import load_scans
from scanqc.registration.transforms import apply, invert, make_transform, pose_error

from .conftest import BUNNY, assert_pose_close
from .test_cli import scanqc

FAR = np.array([5.0e6, 4.2e6, 310.0])  # a projected survey frame: metres from the grid's origin


def write_e57(path, scans):
    """scans: (points in the scan's frame, pose to the file's frame or None, colours or None)."""
    import pye57
    from scipy.spatial.transform import Rotation

    e = pye57.E57(str(path), mode="w")
    for P, T, C in scans:
        d = {
            "cartesianX": P[:, 0],
            "cartesianY": P[:, 1],
            "cartesianZ": P[:, 2],
            "intensity": np.linspace(0, 1, len(P)),
        }
        if C is not None:
            for k, f in enumerate(("colorRed", "colorGreen", "colorBlue")):
                d[f] = np.rint(C[:, k] * 255).astype(np.uint8)
        kw = {}
        if T is not None:
            q = Rotation.from_matrix(T[:3, :3]).as_quat()
            kw = {"rotation": np.r_[q[3], q[:3]], "translation": T[:3, 3]}
        e.write_scan_raw(d, **kw)
    e.close()


@pytest.fixture(scope="module")
def bun045():
    return load_points(BUNNY / "bun045.ply")


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_keeps_survey_coordinates_colours_and_intensity(tmp_path, bun045, ext):
    P = bun045.points + FAR
    C = np.random.default_rng(0).random((len(P), 3))
    src = PointCloud(
        P, C, None, "bun", {"las_scale": [1e-5] * 3, "las_offset": list(FAR), "intensity": np.arange(len(P)) % 60000}
    )
    save_points(tmp_path / f"b.{ext}", src)
    back = load(tmp_path / f"b.{ext}")
    assert len(back) == len(P) and back.meta["format"] == ext
    assert np.abs(back.points - P).max() <= 0.5e-5 + 1e-9  # the file's own resolution, 5e6 m from the origin
    assert back.meta["las_offset"] == list(FAR) and back.meta["las_scale"] == [1e-5] * 3
    assert np.abs(back.colors - C).max() < 1 / 65535
    np.testing.assert_array_equal(back.meta["intensity"], np.arange(len(P)) % 60000)


def test_align_takes_laz_and_e57_and_answers_in_the_files_frames(tmp_path, bunny_gt):
    """bun045 as a single-scan E57 in its scanner's frame, bun000 as a LAZ 5e6 m from the origin:
    the pose maps one file's frame onto the other's to the bunny's tolerance."""
    s, t = load_points(BUNNY / "bun045.ply"), load_points(BUNNY / "bun000.ply")
    write_e57(tmp_path / "s.e57", [(s.points, None, None)])
    save_points(
        tmp_path / "t.laz",
        PointCloud(t.points + FAR, None, None, "t", {"las_scale": [1e-5] * 3, "las_offset": list(FAR)}),
    )
    p = scanqc("align", tmp_path / "s.e57", tmp_path / "t.laz", "--json", "--save-aligned", tmp_path / "aligned.laz")
    assert p.returncode == 0, p.stderr
    T = np.asarray(json.loads(p.stdout)["T_target_source"])
    assert_pose_close(T, make_transform(None, FAR) @ bunny_gt("bun045", "bun000"), rot_tol_deg=2.0, trans_tol=0.002)
    moved = load(tmp_path / "aligned.laz")
    assert np.abs(moved.points - apply(T, s.points)).max() < 1e-4  # written in the target's frame, 0.1 mm grid or finer


def test_e57_scans_come_with_their_poses_and_load_as_one_cloud(tmp_path, bunny_poses):
    names = ("bun000", "bun045")
    clouds = [load_points(BUNNY / f"{n}.ply").points for n in names]
    poses = [make_transform(None, FAR) @ bunny_poses[f"{n}.ply"] for n in names]
    C = np.random.default_rng(1).random((len(clouds[1]), 3))
    write_e57(tmp_path / "two.e57", [(clouds[0], poses[0], None), (clouds[1], poses[1], C)])
    scans = load_scans(tmp_path / "two.e57")
    assert [len(s.cloud) for s in scans] == [len(c) for c in clouds]
    for s, T in zip(scans, poses):
        rot, tr = pose_error(s.pose, T)
        assert rot < 1e-6 and tr < 1e-6
    np.testing.assert_allclose(scans[1].cloud.colors, np.rint(C * 255) / 255, atol=1e-12)
    whole = load(tmp_path / "two.e57")
    assert len(whole) == sum(map(len, clouds)) and whole.colors is None  # one scan has no colours
    np.testing.assert_allclose(whole.points[: len(clouds[0])], apply(poses[0], clouds[0]), atol=1e-6)


def test_ptx_grid_with_its_registration_matrix(tmp_path, bun045):
    P = bun045.points[:600]
    T = make_transform(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), FAR)
    with open(tmp_path / "a.ptx", "w") as f:
        f.write("30\n21\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n")
        M = T.T  # PTX writes the matrix for row vectors: translation on the last line
        f.writelines(" ".join(f"{v:.10g}" for v in row) + "\n" for row in M)
        for k in range(630):  # 600 returns then 30 cells without one
            x, y, z = P[k] if k < 600 else (0, 0, 0)
            f.write(f"{x:.9f} {y:.9f} {z:.9f} 0.5 10 20 30\n")
    (s,) = load_scans(tmp_path / "a.ptx")
    assert len(s.cloud) == 600 and s.cloud.meta["grid"] == [30, 21]
    np.testing.assert_allclose(load(tmp_path / "a.ptx").points, apply(T, P), atol=1e-6)
    np.testing.assert_allclose(s.cloud.colors[0], [10 / 255, 20 / 255, 30 / 255])


def _las(tmp_path, bun045, ext="laz"):
    save_points(tmp_path / f"g.{ext}", PointCloud(bun045.points + FAR, None, None, "g"))
    return (tmp_path / f"g.{ext}").read_bytes()


def _refused(path, *words):
    with pytest.raises(InputError) as e:
        load(path)
    assert str(path) in str(e.value)
    for w in words:
        assert w in e.value.reason
    p = scanqc("align", path, BUNNY / "bun000.ply")
    assert p.returncode == 2 and str(path) in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_truncated_laz_and_las_are_refused_naming_the_file(tmp_path, bun045):
    for ext in ("laz", "las"):
        b = _las(tmp_path, bun045, ext)
        (tmp_path / f"cut.{ext}").write_bytes(b[: len(b) * 2 // 3])
        _refused(tmp_path / f"cut.{ext}", "truncated")


def test_a_las_header_that_lies_about_its_count_allocates_nothing(tmp_path, bun045):
    b = bytearray(_las(tmp_path, bun045, "las"))
    b[107:111] = struct.pack("<I", 4_000_000_000)  # legacy point count (LAS 1.2 header, offset 107)
    (tmp_path / "lie.las").write_bytes(bytes(b))
    _refused(tmp_path / "lie.las", "claims")


def test_las_without_points_and_truncated_e57(tmp_path, bun045):
    import laspy

    laspy.LasData(laspy.LasHeader(point_format=0, version="1.2")).write(str(tmp_path / "empty.las"))
    _refused(tmp_path / "empty.las", "no points")
    write_e57(tmp_path / "ok.e57", [(bun045.points, None, None)])
    b = (tmp_path / "ok.e57").read_bytes()
    (tmp_path / "cut.e57").write_bytes(b[: len(b) // 2])
    _refused(tmp_path / "cut.e57", "E57")
    (tmp_path / "cut.ptx").write_text(
        "100\n100\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 2 3 0.5\n"
    )
    _refused(tmp_path / "cut.ptx", "claims")


STITCHED = ("bun000", "bun045", "bun090", "bun315")


def _bunny_e57(path, bunny_poses, *, wrong=None, posed=True):
    from scanqc.registration.transforms import exp_se3

    scans = []
    for n in STITCHED:
        T = make_transform(None, FAR) @ bunny_poses[f"{n}.ply"]
        if n == wrong:  # a stored pose 149 deg off about the turntable's axis: beyond any ICP's reach
            T = T @ exp_se3(np.r_[0.0, 2.6, 0.0, 0.01, 0.0, 0.0])
        scans.append((load_points(BUNNY / f"{n}.ply").points, T if posed else None, None))
    write_e57(path, scans)


def test_stitch_one_e57_checks_its_stored_poses(tmp_path, bunny_poses):
    """`scanqc stitch FILE.e57`: the scans inside, started from their stored poses; a wrong one is
    caught by the trust rule, registered from scratch and said; every scan lands on the truth."""
    _bunny_e57(tmp_path / "bunny.e57", bunny_poses, wrong="bun090")
    p = scanqc("stitch", tmp_path / "bunny.e57", "--out", tmp_path / "out", "--json", "--fuse", "none")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["status"] == "ok" and len(d["poses"]) == 4
    G0 = bunny_poses["bun000.ply"]
    for k, n in enumerate(STITCHED):
        assert_pose_close(
            np.asarray(d["poses"][f"bunny.e57#Scan {k}"]),
            invert(G0) @ bunny_poses[f"{n}.ply"],
            rot_tol_deg=1.0,
            trans_tol=0.002,
        )
    (note,) = [w for w in d["diagnostics"]["warnings"] if w.startswith("stored poses")]
    assert "registered from scratch" in note and "Scan 2" in note.split("from scratch")[1]
    assert "Scan 2" not in note.split("from scratch")[0].split("held")[1]


def test_an_e57_without_poses_is_stitched_from_scratch_said_once(tmp_path, bunny_poses):
    from scanqc.registration import stitch_files
    from scanqc.registration.config import StitchConfig

    _bunny_e57(tmp_path / "bare.e57", bunny_poses, posed=False)
    r = stitch_files([tmp_path / "bare.e57"], config=StitchConfig(fusion="none"))
    assert r.status == "ok" and len(r.poses) == 4
    said = [w for w in r.warnings if "no stored poses" in w]
    assert len(said) == 1 and "bare.e57" in said[0]
    assert not any(w.startswith("stored poses") for w in r.warnings)
