"""A LiDAR sequence with an exact ground truth: a ray-cast town (an uneven road, buildings along it, poles,
parked cars) seen by a spinning multi-beam sensor on a car that drives a closed loop and slows for the
corners (Open3D's RaycastingScene on the CPU).

    .venv/bin/python bench/simulate_lidar.py OUT_DIR [--frames 300] [--beams 64] [--flat] [--skew]

OUT_DIR gets frames/000000.bin ... (KITTI: float32 x y z intensity, in the sensor's frame) and
ground_truth.txt (KITTI poses T_world_sensor, the first the identity). ``--flat``: a perfectly flat road
(a flat ground's scan rings bias point-to-point ICP in pitch). ``--skew``: the sensor moves during each sweep,
as a real one does (each column measured from its own pose), and the frames are PLYs with a time ``t`` a point."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

SENSOR_HEIGHT = 1.8


def _box(lo, hi):
    import open3d as o3d

    b = o3d.geometry.TriangleMesh.create_box(*(np.asarray(hi) - np.asarray(lo)))
    b.translate(np.asarray(lo, float))
    return b


def town(seed: int = 0, flat: bool = False):
    """The scene's meshes: a 260 x 200 m ground (gentle waves unless flat), buildings outside and inside a
    rounded-rectangle loop road, poles and parked cars beside it."""
    import open3d as o3d

    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(-130, 130, 131), np.linspace(-100, 100, 101))
    z = ground_z(x, y, flat)
    V = np.c_[x.ravel(), y.ravel(), z.ravel()]
    nx = x.shape[1]
    q = np.arange(x.size).reshape(x.shape)[:-1, :-1].ravel()
    F = np.r_[np.c_[q, q + 1, q + nx], np.c_[q + 1, q + nx + 1, q + nx]]
    meshes = [o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F))]
    for side in (-1, 1):
        for k in np.arange(-70, 71, 14):  # buildings along the long sides, outside (+-52 m) and inside (+-28 m)
            for off, depth in ((52.0, 12.0), (20.0, 8.0)):
                if off < 30 and abs(k) > 56:  # (not over the short sides' road)
                    continue
                w, h = rng.uniform(8, 12), rng.uniform(6, 20)
                y0 = side * off
                meshes.append(
                    _box((k - w / 2, min(y0, y0 + side * depth), -1), (k + w / 2, max(y0, y0 + side * depth), h))
                )
        for k in np.arange(-32, 33, 12):  # and along the short sides
            w, h = rng.uniform(6, 10), rng.uniform(6, 15)
            x0 = side * 96.0
            meshes.append(_box((min(x0, x0 + side * 10), k - w / 2, -1), (max(x0, x0 + side * 10), k + w / 2, h)))
    for t in np.linspace(0, 1, 40, endpoint=False):  # poles and parked cars just off the road
        p, heading = loop_point(t)
        normal = np.array([-np.sin(heading), np.cos(heading), 0.0])
        pole = o3d.geometry.TriangleMesh.create_cylinder(0.15, 6.0)
        pole.translate(p + 6.5 * normal + [0, 0, 2.5])
        meshes.append(pole)
        if rng.random() < 0.5:
            c = p - 5.0 * normal
            meshes.append(_box(c - [2.0, 1.0, 0.5], c + [2.0, 1.0, 1.0]))
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    return scene


def ground_z(x, y, flat: bool = False):
    """The road's height: gentle waves (0.5 m over tens of metres), or none."""
    if flat:
        return np.zeros_like(np.asarray(x, dtype=float))
    return 0.35 * np.sin(x / 17.0) * np.cos(y / 23.0) + 0.15 * np.sin((x + y) / 9.0)


def loop_point(t: float) -> tuple[np.ndarray, float]:
    """Position and heading at fraction t of the loop: a 150 x 76 m rounded rectangle (corner radius 14 m)."""
    a, b, r = 75.0, 38.0, 14.0
    straight = [2 * (a - r), 2 * (b - r)]
    arc = np.pi * r / 2
    L = 2 * sum(straight) + 4 * arc
    s = (t % 1.0) * L
    corners = [(a - r, -b + r), (a - r, b - r), (-a + r, b - r), (-a + r, -b + r)]
    starts = [(-a + r, -b), (a, -b + r), (a - r, b), (-a, b - r)]
    for k in range(4):
        seg = straight[k % 2]
        h0 = k * np.pi / 2
        d = np.array([np.cos(h0), np.sin(h0), 0.0])
        if s <= seg:
            return np.array([*starts[k], 0.0]) + s * d, h0
        s -= seg
        if s <= arc:
            phi = s / r
            c = np.array([*corners[k], 0.0])
            ang = h0 - np.pi / 2 + phi
            return c + r * np.array([np.cos(ang), np.sin(ang), 0.0]), h0 + phi
        s -= arc
    return np.array([*starts[0], 0.0]), 0.0


def drive(frames: int, flat: bool = False) -> np.ndarray:
    """(frames, 4, 4) T_world_sensor around the loop once, slower in the corners (the speed follows the
    heading's change), the sensor at the road's height plus SENSOR_HEIGHT (evenly spaced in time: ask for
    frames * k poses for k a frame)."""
    ts = np.linspace(0, 1, 4000, endpoint=False)
    h = np.unwrap([loop_point(t)[1] for t in ts])
    turn = np.abs(np.gradient(h))
    speed = 1.0 / (1.0 + turn / turn.max())  # half speed in the corners
    s = np.r_[0.0, np.cumsum(1.0 / speed[:-1])]
    s /= s[-1] + 1.0 / speed[-1]
    t_of_frame = np.interp(np.linspace(0, 1, frames, endpoint=False), s, ts)
    poses = np.tile(np.eye(4), (frames, 1, 1))
    for k, t in enumerate(t_of_frame):
        p, heading = loop_point(t)
        p[2] = float(ground_z(p[0], p[1], flat)) + SENSOR_HEIGHT
        c, s_ = np.cos(heading), np.sin(heading)
        poses[k, :3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
        poses[k, :3, 3] = p
    return poses


def scan(scene, T: np.ndarray, *, beams: int = 64, columns: int = 1024, max_range: float = 80.0, noise=0.02, rng=None):
    """One sweep from pose T: (N, 4) float32 x y z intensity in the sensor's frame (no hit: no point). With T
    (M, 4, 4), the poses the sensor passes through during the sweep, in time order (a moving sensor): each
    column is measured from the pose of its time, in that pose's frame, as a real spinning sensor reports it,
    and a fifth column is each point's time in the sweep (seconds at 10 Hz)."""
    import open3d as o3d

    rng = rng or np.random.default_rng(0)
    el = np.deg2rad(np.linspace(-24.8, 2.0, beams))
    az = np.linspace(-np.pi, np.pi, columns, endpoint=False)
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    Ts = T.reshape(-1, 4, 4)
    column = np.tile(np.arange(columns), beams)  # the sweep's order: azimuth, all beams at once
    at = column * len(Ts) // columns  # the pose each column is measured from
    world_d = np.einsum("nij,nj->ni", Ts[at, :3, :3], d)
    o = Ts[at, :3, 3]
    rays = o3d.core.Tensor(np.c_[o, world_d].astype(np.float32))
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy().astype(np.float64)
    ok = np.isfinite(t) & (t < max_range) & (t > 1.0)
    r = t[ok] + rng.normal(0, noise, ok.sum())
    n = hit["primitive_normals"].numpy()[ok]
    intensity = np.abs(np.einsum("ij,ij->i", n, world_d[ok]))
    out = np.c_[d[ok] * r[:, None], intensity]
    if T.ndim == 3:
        out = np.c_[out, 0.1 * column[ok] / columns]
    return out.astype(np.float32)


SUB = 64  # poses a sweep of a moving sensor (``--skew``): 1.3 cm apart at 0.85 m a frame


def write_ply(path: Path, rows: np.ndarray) -> None:
    """x y z intensity t (float32) as a binary PLY, the layout a LiDAR driver's export has."""
    head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(rows)}\n"
    head += "".join(f"property float {n}\n" for n in ("x", "y", "z", "intensity", "t")) + "end_header\n"
    path.write_bytes(head.encode("ascii") + np.ascontiguousarray(rows, "<f4").tobytes())


def simulate(
    out: Path,
    frames: int = 500,
    beams: int = 64,
    columns: int = 1024,
    flat: bool = False,
    seed: int = 0,
    first=None,
    skew: bool = False,
):
    """Write the sequence (the first ``first`` frames of a ``frames``-frame loop when given); returns the truth.
    ``skew``: the sensor moves during each sweep (SUB poses a sweep, the frame's own at mid-sweep), and the
    frames are PLYs with each point's time ``t``."""
    from scanqc.registration.sequence.trajectory import write_kitti

    scene = town(seed, flat)
    sub = SUB if skew else 1
    fine = drive(frames * sub, flat)
    poses = fine[::sub][:first]
    rel = np.einsum("ij,njk->nik", np.linalg.inv(poses[0]), poses)  # the first frame the identity
    (out / "frames").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for k, T in enumerate(poses):
        if skew:  # the poses of the sweep about the frame's (the loop is closed: wrap at its start)
            sweep = fine[(k * sub - sub // 2 + np.arange(sub)) % len(fine)]
            write_ply(out / "frames" / f"{k:06d}.ply", scan(scene, sweep, beams=beams, columns=columns, rng=rng))
        else:
            scan(scene, T, beams=beams, columns=columns, rng=rng).tofile(out / "frames" / f"{k:06d}.bin")
    write_kitti(out / "ground_truth.txt", rel)
    return rel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--beams", type=int, default=64)
    ap.add_argument("--columns", type=int, default=1024)
    ap.add_argument("--flat", action="store_true")
    ap.add_argument("--skew", action="store_true", help="the sensor moves during a sweep; PLY frames with times")
    a = ap.parse_args()
    rel = simulate(a.out, a.frames, a.beams, a.columns, a.flat, skew=a.skew)
    length = np.linalg.norm(np.diff(rel[:, :3, 3], axis=0), axis=1).sum()
    print(f"{a.frames} frames, {length:.1f} m, written to {a.out}")


if __name__ == "__main__":
    main()
