"""The odometry job (:func:`odometry_folder`) and its files in one folder, all or nothing: poses.txt (KITTI:
T_world_sensor a frame, the first the identity), trajectory.tum, map.laz (the world-frame voxel map with
intensity) and summary.json."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

Progress = Callable[[str, float, str], None]


def _quiet(stage: str, fraction: float, message: str) -> None:
    pass


def odometry_folder(
    folder, out: Path, *, config=None, topic: str | None = None, on_progress: Progress = _quiet
) -> tuple[object, dict]:
    """A folder of frames, or a ROS bag (its PointCloud2 ``topic``), to the outputs in ``out``: (result, summary)."""
    from scanqc.app.outputs import staged, writable_dir
    from scanqc.registration import __version__
    from scanqc.registration.result import jsonable
    from scanqc.registration.sequence import bags
    from scanqc.registration.sequence.frames import frames, list_frames
    from scanqc.registration.sequence.odometry import odometry

    writable_dir(out, create=False)
    skipped: dict[str, str] = {}
    if bags.is_bag(folder):
        topic = bags.choose_topic(folder, topic)
        source, total = bags.bag_frames(folder, topic, skipped), bags.count(folder, topic)
    else:
        files = list_frames(folder)
        source, total = frames(files, skipped), len(files)
    result = odometry(source, config=config, on_progress=on_progress, total=total)
    summ = result.to_dict() | {"skipped": skipped, "input": str(folder), "topic": topic, "version": __version__}
    summ["names"] = list(result.names)
    if len(result.names) < 2:
        summ["status"] = "failed"
    summ["reason"] = _reason(result, skipped, summ["status"])
    on_progress("write", 0.97, f"writing {out}")
    with staged(Path(out)) as tmp:
        files_out = _write(result, tmp) if summ["status"] == "ok" else {}
        summ["files"] = {k: str(Path(out) / v) for k, v in files_out.items()} | {
            "summary": str(Path(out) / "summary.json")
        }
        (tmp / "summary.json").write_text(json.dumps(jsonable(summ), indent=1, allow_nan=False) + "\n")
    return result, jsonable(summ)


def _reason(result, skipped: dict, status: str) -> str:
    n = len(result.names)
    if n < 2:
        return f"{n} readable frame(s): a trajectory needs at least 2 ({len(skipped)} skipped)"
    text = f"{n} frames registered, {len(result.flagged)} flagged (their pose predicted), {len(skipped)} skipped"
    return text if status == "ok" else text + ": more than half the frames could not be registered"


def _write(result, tmp: Path) -> dict:
    from scanqc.registration.sequence.trajectory import write_kitti, write_tum

    write_kitti(tmp / "poses.txt", result.poses)
    stamps = result.stamps  # a bag's message times; else a frame every 0.1 s (10 Hz), from 0
    if len(stamps) != len(result.poses) or not np.all(np.isfinite(stamps)):
        stamps = np.arange(len(result.poses)) * 0.1
    write_tum(tmp / "trajectory.tum", result.poses, stamps)
    if not result.config.map_every:  # no map asked for (a long run's memory kept flat)
        return {"poses": "poses.txt", "trajectory": "trajectory.tum"}
    write_map(tmp / "map.laz", result.map_points, result.map_intensity)
    return {"poses": "poses.txt", "trajectory": "trajectory.tum", "map": "map.laz"}


def write_map(path: Path, P: np.ndarray, intensity) -> None:
    """LAS 1.4 point format 0 (LAZ by lazrs), 1 mm scale, intensity scaled to 16 bits when the frames had it."""
    import laspy

    header = laspy.LasHeader(point_format=0, version="1.4")
    header.scales = np.array([1e-3] * 3)
    header.offsets = np.floor(P.min(axis=0)) if len(P) else np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = P[:, 0], P[:, 1], P[:, 2]
    if intensity is not None and len(P):
        i = np.asarray(intensity, dtype=np.float64)
        top = float(i.max()) or 1.0
        las.intensity = np.round(np.clip(i / top, 0, 1) * 65535).astype(np.uint16)
    las.write(str(path))
