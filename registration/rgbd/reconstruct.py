"""An RGB-D sequence to camera poses and a coloured mesh (``scanqc rgbd``).

    frames -> frame-to-model colored ICP odometry -> keyframe pose graph with loop closures -> TSDF with colour

- **Layouts**: the Redwood / Open3D one (``color/`` and ``depth/`` images paired in name order, a
  camera JSON in Open3D's ``PinholeCameraIntrinsic`` format, depth in millimetres) and the TUM one
  (``rgb.txt`` and ``depth.txt`` lists associated by timestamp, depth x 5000; TUM's fr1 calibration
  unless a camera JSON is given).
- **Odometry**: each frame's coloured cloud is registered by colored ICP (:mod:`scanqc.registration.icp.colored`)
  against the model, the previous keyframes fused into one cloud, from the constant-velocity guess.
  A frame that does not register is reported and left out (never placed by a guess).
- **Pose graph**: one node per keyframe, odometry edges between consecutive ones and a loop-closure
  edge wherever a keyframe registers (global stage, colored ICP, the trust checks) with an earlier,
  non-adjacent one; optimised by Open3D's global optimisation with line processes.
- **Fusion**: Open3D's TSDF volume with colour over the placed frames' extent; the mesh is its
  marching-cubes surface.

Poses are camera-to-world, the first frame the identity (in metres).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError
from scanqc.registration.io.rgbd import intrinsics, read_frame

IMAGES = (".png", ".jpg", ".jpeg")
TUM_FR1 = (517.3, 516.5, 318.6, 255.3)


@dataclass(frozen=True)
class Frame:
    color: Path | None
    depth: Path


@dataclass(frozen=True)
class Sequence:
    frames: tuple[Frame, ...]
    K: NDArray[np.float64]
    depth_scale: float
    layout: str


def read_intrinsics(path: Path) -> NDArray[np.float64]:
    """Open3D's camera JSON (``intrinsic_matrix`` column-major) or a plain {fx, fy, cx, cy}."""
    try:
        d = json.loads(Path(path).read_text())
        if "intrinsic_matrix" in d:
            K = np.asarray(d["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
            return intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        return intrinsics(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"cannot read camera intrinsics ({exc})", path=str(path)) from None


def _tum_list(path: Path) -> list[tuple[float, str]]:
    out = []
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            t, f = line.split()[:2]
            out.append((float(t), f))
    return out


def find_sequence(folder: Path, *, K: NDArray | None = None, depth_scale: float | None = None) -> Sequence:
    """The frames of a Redwood- or TUM-layout folder (see the module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder of RGB-D frames", path=str(folder))
    cams = sorted(folder.glob("*.json"))
    if (folder / "rgb.txt").exists() and (folder / "depth.txt").exists():
        rgb, dep = _tum_list(folder / "rgb.txt"), _tum_list(folder / "depth.txt")
        ts = np.array([t for t, _ in rgb])
        frames = []
        for t, f in dep:  # each depth image with the colour image nearest in time (TUM's association, 0.02 s)
            k = int(np.argmin(np.abs(ts - t))) if len(ts) else -1
            frames.append(Frame(folder / rgb[k][1] if k >= 0 and abs(ts[k] - t) < 0.02 else None, folder / f))
        K = K if K is not None else (read_intrinsics(cams[0]) if cams else intrinsics(*TUM_FR1))
        return Sequence(tuple(frames), K, depth_scale or 5000.0, "tum")
    depth = sorted(p for p in (folder / "depth").glob("*") if p.suffix.lower() in IMAGES)
    color = sorted(p for p in (folder / "color").glob("*") if p.suffix.lower() in IMAGES)
    if not depth:
        raise InputError("no depth/ images (Redwood layout) and no rgb.txt + depth.txt (TUM layout)", path=str(folder))
    if color and len(color) != len(depth):
        raise InputError(f"{len(color)} colour and {len(depth)} depth images: they must pair up", path=str(folder))
    if K is None:
        if not cams:
            raise InputError("no camera JSON in the folder: give --intrinsics", path=str(folder))
        K = read_intrinsics(cams[0])
    frames = tuple(Frame(color[i] if color else None, d) for i, d in enumerate(depth))
    return Sequence(frames, K, depth_scale or 1000.0, "redwood")


@dataclass(frozen=True, eq=False)
class RgbdResult:
    poses: tuple  # camera-to-world 4 x 4 per frame (None for a frame left out)
    mesh: object | None  # scanqc.registration.geometry.Mesh with vertex colours
    keyframes: tuple[int, ...]
    loops: tuple[tuple[int, int], ...]
    left_out: dict  # frame -> reason
    timings: dict

    @property
    def ok(self) -> bool:
        """A surface came out (the first frame is the world frame, always placed)."""
        return self.mesh is not None

    @property
    def reason(self) -> str:
        placed = sum(p is not None for p in self.poses)
        return f"{placed} of {len(self.poses)} frames placed, {len(self.loops)} loop closures" + (
            "" if self.mesh is not None else "; the frames fused to no surface"
        )

    def to_dict(self) -> dict:
        return {
            "status": "ok" if self.ok else "failed",
            "poses": [None if p is None else np.asarray(p).tolist() for p in self.poses],
            "keyframes": list(self.keyframes),
            "loop_closures": [list(x) for x in self.loops],
            "left_out": {str(k): v for k, v in self.left_out.items()},
            "mesh": None
            if self.mesh is None
            else {"vertices": len(self.mesh.vertices), "triangles": len(self.mesh.faces)},
            "timings": dict(self.timings),
        }


def write_trajectory_log(path: Path, poses) -> None:
    """Open3D / Redwood ``.log``: ``i i i+1`` then the 4 x 4 camera-to-world matrix, per placed frame."""
    lines = []
    for i, T in enumerate(poses):
        if T is not None:
            lines.append(f"{i} {i} {i + 1}")
            lines += [" ".join(f"{v:.12g}" for v in row) for row in np.asarray(T)]
    Path(path).write_text("\n".join(lines) + "\n")


def reconstruct(seq: Sequence, *, keyframe_every: int = 5, voxel: float = 0.01, say=None) -> RgbdResult:
    """Poses and the fused coloured mesh of a sequence (see the module docstring)."""
    from scanqc.registration.rgbd.track import fuse, track

    say = say or (lambda stage, frac, msg: None)
    t0 = time.perf_counter()
    clouds = [read_frame(f.color, f.depth, seq.K, depth_scale=seq.depth_scale, stride=2) for f in seq.frames]
    say("odometry", 0.05, f"{len(clouds)} frames")
    poses, keys, loops, left = track(clouds, keyframe_every=keyframe_every, voxel=voxel, say=say)
    t1 = time.perf_counter()
    say("fusion", 0.85, "TSDF with colour")
    mesh = fuse(seq, clouds, poses, voxel=voxel)
    return RgbdResult(
        tuple(poses),
        mesh,
        tuple(keys),
        tuple(loops),
        left,
        {"odometry_s": t1 - t0, "fusion_s": time.perf_counter() - t1, "total_s": time.perf_counter() - t0},
    )
