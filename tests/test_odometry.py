"""LiDAR odometry (issue 35) on a simulated sequence with an exact ground truth (bench/simulate_lidar.py: a
ray-cast town, a 64-beam sensor on a car): the trajectory within centimetres and well under 0.5 % relative
error, every output written; a corrupt frame in the middle is skipped and said, an empty folder, mixed formats
and bad options are exit 2, a frame of three points is flagged, not a crash."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from scanqc.registration.sequence.trajectory import read_kitti, trajectory_error

from .test_cli import scanqc

pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from bench.simulate_lidar import simulate

    d = tmp_path_factory.mktemp("lidar")
    simulate(d, frames=500, columns=512, first=60)  # 60 frames of the loop: a straight and a corner
    return d


def test_odometry_follows_the_true_trajectory(sequence, tmp_path):
    out = tmp_path / "odo"
    p = scanqc("odometry", sequence / "frames", "--out", out, "--max-range", "80", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["status"] == "ok" and s["frames"] == 60 and not s["flagged"] and not s["skipped"]
    est, gt = read_kitti(out / "poses.txt"), read_kitti(sequence / "ground_truth.txt")
    np.testing.assert_allclose(est[0], np.eye(4), atol=1e-12)
    e = trajectory_error(est, gt)
    assert e.ate_rmse < 0.05 and e.translation_pct < 0.5, e.to_dict()
    rows = np.loadtxt(out / "trajectory.tum")
    assert rows.shape == (60, 8) and np.allclose(rows[:, 1:4], est[:, :3, 3], atol=1e-6)
    import laspy

    las = laspy.read(out / "map.laz")
    assert len(las.points) == s["map_points"] > 1000 and las.intensity.max() > 0
    p = scanqc("trajectory-error", out / "poses.txt", sequence / "ground_truth.txt", "--json")
    assert json.loads(p.stdout)["ate"]["rmse"] == pytest.approx(e.ate_rmse)


def test_bad_frames_are_said_and_the_rest_registered(sequence, tmp_path):
    frames = tmp_path / "frames"
    shutil.copytree(sequence / "frames", frames)
    for f in sorted(frames.iterdir())[30:]:
        f.unlink()
    (frames / "000010.bin").write_bytes(b"\x00" * 13)  # corrupt: not whole points
    np.array([[5.0, 0, 0, 1], [0, 5, 0, 1], [np.nan, 0, 0, 1]], np.float32).tofile(frames / "000011.bin")
    p = scanqc("odometry", frames, "--out", tmp_path / "o", "--max-range", "80", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert "000010.bin" in s["skipped"] and "000010.bin" in p.stderr and "16 bytes" in s["skipped"]["000010.bin"]
    assert "000011.bin" in s["flagged"] and s["frames"] == 29
    empty = tmp_path / "empty"
    empty.mkdir()
    p = scanqc("odometry", empty, "--out", tmp_path / "e")
    assert p.returncode == 2 and "no frames" in p.stderr and not (tmp_path / "e").exists()
    (frames / "extra.ply").write_text("ply\n")
    p = scanqc("odometry", frames, "--out", tmp_path / "m")
    assert p.returncode == 2 and "mixed formats" in p.stderr
    p = scanqc("odometry", sequence / "frames", "--out", tmp_path / "r", "--max-range", "-5")
    assert p.returncode == 2 and "max_range" in p.stderr


@pytest.mark.slow
def test_a_closed_loop_ends_where_it_began(tmp_path):
    """The whole simulated loop (427 m, 500 frames of 512 columns, the sensor halving its speed and starting to
    turn from one frame to the next at each corner): the trajectory within centimetres and well under 0.5 %; the
    last keyframe is recognised as the first place, verified, and the pose graph brings the loop's end back to
    its start; without loop closure the same frames end farther from it."""
    from bench.simulate_lidar import simulate
    from scanqc.registration.sequence.frames import frames, list_frames
    from scanqc.registration.sequence.odometry import OdometryConfig, odometry

    gt = simulate(tmp_path, frames=500, columns=512)
    files = list_frames(tmp_path / "frames")
    closed = odometry(frames(files, {}), config=OdometryConfig(max_range=80.0))
    open_ = odometry(frames(files, {}), config=OdometryConfig(max_range=80.0, loop_closure=False))
    assert closed.loop_closures and closed.loop_closures[-1]["with_frame"] <= 5
    assert all(c["frame"] > 400 for c in closed.loop_closures)  # no false loop along the way
    end = lambda r: np.linalg.norm(r.poses[-1][:3, 3] - gt[-1][:3, 3])  # noqa: E731
    assert end(closed) < end(open_) and end(closed) < 0.05
    e_closed, e_open = trajectory_error(closed.poses, gt), trajectory_error(open_.poses, gt)
    assert e_closed.ate_rmse < e_open.ate_rmse and e_closed.ate_rmse < 0.05 and e_closed.translation_pct < 0.1


def _bag(path, frames_dir, *, topic="/points", corrupt_at=None):
    """A ROS 2 bag (rosbags' writer) of the frames as sensor_msgs/PointCloud2 on ``topic``."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    PC2, PF = ts.types["sensor_msgs/msg/PointCloud2"], ts.types["sensor_msgs/msg/PointField"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    names = ("x", "y", "z", "intensity") + (("t",) if next(frames_dir.iterdir()).suffix == ".ply" else ())
    fields = [PF(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate(names)]
    step = 4 * len(names)
    with Writer(path, version=8) as w:
        conn = w.add_connection(topic, PC2.__msgtype__, typestore=ts)
        w.add_connection("/imu_name", "std_msgs/msg/String", typestore=ts)
        for k, f in enumerate(sorted(frames_dir.iterdir())):
            raw = f.read_bytes()
            P = np.frombuffer(raw[raw.index(b"end_header\n") + 11 :] if f.suffix == ".ply" else raw, np.float32)
            n = len(P) // len(names) + (10 if k == corrupt_at else 0)  # a message claiming more points than it has
            msg = PC2(
                header=Header(stamp=Time(sec=k // 10, nanosec=(k % 10) * 10**8), frame_id="lidar"),
                height=1,
                width=n,
                fields=fields,
                is_bigendian=False,
                point_step=step,
                row_step=step * n,
                data=P.copy().view(np.uint8),
                is_dense=True,
            )
            w.write(conn, k * 10**8, ts.serialize_cdr(msg, PC2.__msgtype__))


def test_a_ros2_bag_is_read_by_its_topic(sequence, tmp_path):
    frames = tmp_path / "frames"
    shutil.copytree(sequence / "frames", frames)
    for f in sorted(frames.iterdir())[30:]:
        f.unlink()
    _bag(tmp_path / "drive", frames, corrupt_at=12)
    p = scanqc("odometry", tmp_path / "drive", "--out", tmp_path / "o", "--max-range", "80", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["topic"] == "/points" and s["frames"] == 29 and len(s["skipped"]) == 1
    e = trajectory_error(
        read_kitti(tmp_path / "o" / "poses.txt"), np.delete(read_kitti(sequence / "ground_truth.txt")[:30], 12, 0)
    )
    assert e.ate_rmse < 0.05
    p = scanqc("odometry", tmp_path / "drive", "--out", tmp_path / "t", "--topic", "/lidar")
    assert p.returncode == 2 and "no topic /lidar" in p.stderr and "/points" in p.stderr
    p = scanqc("odometry", tmp_path / "drive", "--out", tmp_path / "t", "--topic", "/imu_name")
    assert p.returncode == 2 and "not sensor_msgs/PointCloud2" in p.stderr


def test_point_times_are_read_from_ply_pcd_las_and_a_bag(tmp_path):
    """Each point's time comes with it from every format a LiDAR frame is written in, NaN rows dropped from
    the times as from the points."""
    import laspy

    from scanqc.registration.io import load_points
    from scanqc.registration.sequence.frames import read_frame

    rng = np.random.default_rng(0)
    P = rng.uniform(-20, 20, (500, 3))
    t = np.sort(rng.uniform(0, 0.1, 500))
    P[7] = np.nan  # dropped, and its time with it
    want = np.delete(t, 7)
    from bench.simulate_lidar import write_ply

    write_ply(tmp_path / "a.ply", np.c_[P, np.full(500, 3.0), t])
    f = read_frame(tmp_path / "a.ply")
    np.testing.assert_allclose(f.times, want.astype(np.float32), rtol=1e-7)
    assert len(f.points) == 499 and np.all(f.intensity == 3.0)
    head = "VERSION .7\nFIELDS x y z intensity time\nSIZE 4 4 4 4 8\nTYPE F F F F F\nCOUNT 1 1 1 1 1\n"
    head += "WIDTH 500\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 500\n"
    rec = np.zeros(500, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "<f4"), ("t", "<f8")])
    rec["x"], rec["y"], rec["z"], rec["t"] = P[:, 0], P[:, 1], P[:, 2], t
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + rec.tobytes())
    np.testing.assert_allclose(read_frame(tmp_path / "b.pcd").times, want, rtol=0, atol=0)
    rows = "\n".join(f"{x:.6f} {y:.6f} {z:.6f} 1 {s:.9f}" for (x, y, z), s in zip(np.nan_to_num(P, nan=0.0), t))
    (tmp_path / "c.pcd").write_text(head + "DATA ascii\n" + rows + "\n")
    got = read_frame(tmp_path / "c.pcd")  # (the all-zero row is dropped as a frame's zero point)
    np.testing.assert_allclose(got.times, want, atol=1e-9)
    las = laspy.LasData(laspy.LasHeader(point_format=1, version="1.2"))
    las.header.scales, las.header.offsets = [1e-3] * 3, [0.0] * 3
    keep = np.isfinite(P[:, 0])
    las.x, las.y, las.z = P[keep, 0], P[keep, 1], P[keep, 2]
    las.gps_time = 1000.0 + t[keep]
    las.write(tmp_path / "d.las")
    np.testing.assert_allclose(load_points(tmp_path / "d.las").meta["times"], 1000.0 + want, atol=1e-9)
    from scanqc.registration import PointCloud, save_points

    save_points(tmp_path / "e.ply", PointCloud(P[keep]))
    assert read_frame(tmp_path / "e.ply").times is None  # no time field: none, and no deskewing


def test_deskewing_puts_a_moving_sensors_sweep_back_at_mid_sweep():
    """A sweep ray-cast from 64 poses along the drive (the simulator's skew) and deskewed with the true motion
    lands where the mid-sweep pose sees it, within millimetres; as measured it is off by decimetres."""
    from bench.simulate_lidar import SUB, drive, scan, town
    from scanqc.registration.sequence.deskew import deskew, exp, log

    fine = drive(500 * SUB)
    k = 40
    sweep = fine[k * SUB - SUB // 2 + np.arange(SUB)]
    rows = scan(town(0), sweep, beams=16, columns=512, noise=0.0)
    P, t = rows[:, :3].astype(np.float64), rows[:, 4].astype(np.float64)
    at = (np.arange(512) * SUB // 512)[np.rint(t / 0.1 * 512).astype(int)]  # each point's pose
    truth = np.einsum("nij,nj->ni", sweep[at, :3, :3], P) + sweep[at, :3, 3]
    mid = fine[k * SUB]
    motion = np.linalg.inv(fine[(k - 1) * SUB]) @ mid
    err = lambda Q: np.linalg.norm(Q @ mid[:3, :3].T + mid[:3, 3] - truth, axis=1)  # noqa: E731
    assert np.median(err(P)) > 0.1
    assert np.median(err(deskew(P, t, motion))) < 0.01 and np.percentile(err(deskew(P, t, motion)), 99) < 0.03
    np.testing.assert_allclose(exp(log(motion)), motion, atol=1e-12)
    np.testing.assert_allclose(exp(log(motion), 0.5) @ exp(log(motion), 0.5), motion, atol=1e-12)
    assert deskew(P, np.zeros(len(P)), motion) is P  # times that span nothing: nothing moved


def test_a_moving_sensors_frames_are_deskewed_from_files_and_a_bag(tmp_path):
    """Frames of a sensor that moves during its sweeps (PLYs with a time a point): every frame is deskewed, from
    the files and from a bag's PointCloud2 field t, and the trajectory holds; --no-deskew says none was."""
    from bench.simulate_lidar import simulate

    gt = simulate(tmp_path / "seq", frames=500, beams=32, columns=512, first=30, skew=True)
    for src in ("files", "bag"):
        where = tmp_path / "seq" / "frames" if src == "files" else tmp_path / "drive"
        if src == "bag":
            _bag(where, tmp_path / "seq" / "frames")
        p = scanqc("odometry", where, "--out", tmp_path / src, "--max-range", "80", "--json")
        assert p.returncode == 0, p.stderr
        s = json.loads(p.stdout)
        assert s["deskewed_frames"] == s["frames"] == 30, src
        assert trajectory_error(read_kitti(tmp_path / src / "poses.txt"), gt).ate_rmse < 0.05, src
    p = scanqc("odometry", tmp_path / "drive", "--out", tmp_path / "raw", "--max-range", "80", "--no-deskew", "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["deskewed_frames"] == 0


@pytest.mark.slow
def test_deskewing_keeps_a_moving_sensors_loop_true(tmp_path):
    """The whole loop with the sensor moving during each sweep (0.85 m a sweep on average, up to a decimetre and
    more of skew at range in the corners): deskewed, the trajectory stays within centimetres and the loop
    closes; measured as if each sweep were instantaneous, it is several times worse."""
    from bench.simulate_lidar import simulate
    from scanqc.registration.sequence.frames import frames, list_frames
    from scanqc.registration.sequence.odometry import OdometryConfig, odometry

    gt = simulate(tmp_path, frames=500, beams=32, columns=512, skew=True)
    files = list_frames(tmp_path / "frames")
    on = odometry(frames(files, {}), config=OdometryConfig(max_range=80.0))
    off = odometry(frames(files, {}), config=OdometryConfig(max_range=80.0, deskew=False))
    e_on, e_off = trajectory_error(on.poses, gt), trajectory_error(off.poses, gt)
    assert on.deskewed == 500 and off.deskewed == 0
    assert e_on.ate_rmse < 0.1 and e_on.translation_pct < 0.5 and 3 * e_on.ate_rmse < e_off.ate_rmse
    assert on.loop_closures and np.linalg.norm(on.poses[-1][:3, 3] - gt[-1][:3, 3]) < 0.15
