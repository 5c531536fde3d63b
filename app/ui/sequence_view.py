"""A LiDAR sequence opened in the UI (a zip of frames uploaded, or a folder or zip on the server): the
odometry job (``scanqc odometry``'s), its map as an item, the trajectory drawn as a line over it, the loop
closures marked (a label at each and a line to the place it closed on)."""

from __future__ import annotations

import uuid
import zipfile
from pathlib import Path

import numpy as np

TRAJECTORY = (230, 30, 30)
LOOP = (20, 160, 20)
KEYFRAME = (250, 200, 0)
FLAGGED = (240, 120, 0)


MIN_FRAMES = 10  # a folder (or zip) of fewer point files, none of them KITTI .bin, is a few scans to list


def _sequence(names: list[str]) -> bool:
    """KITTI .bin frames; or at least MIN_FRAMES files of one point format numbered alike (frame_0001.pcd,
    1598.1234.pcd: the same name once the digits are taken out), not a folder of scans named by what they are."""
    import re

    from scanqc.registration.sequence.frames import FORMATS

    frames = [Path(n) for n in names if Path(n).suffix.lower() in FORMATS]
    kinds = {p.suffix.lower() for p in frames}
    if len(kinds) != 1 or len(frames) < 2:
        return False
    if kinds == {".bin"}:
        return True
    patterns = {re.sub(r"\d+", "#", p.stem) for p in frames}
    return len(frames) >= MIN_FRAMES and len(patterns) == 1 and "#" in next(iter(patterns))


def is_lidar(path: Path) -> bool:
    """A folder of LiDAR frames, or a zip of one (not an RGB-D sequence, not a folder of a few scans): KITTI
    .bin frames, or at least MIN_FRAMES files of one point format."""
    from scanqc.app.archive import layout_problem

    if path.is_dir():
        return not (path / "depth").is_dir() and _sequence([p.name for p in path.iterdir() if p.is_file()])
    try:
        with zipfile.ZipFile(path) as z:
            names = [m.filename for m in z.infolist() if not m.is_dir()]
    except (zipfile.BadZipFile, OSError):
        return False
    return _sequence(names) and layout_problem(names) != ""


def open_sequence(ws, path: Path, name: str) -> None:
    """Run the odometry on the sequence and show its map, trajectory and loops (any earlier one's go)."""
    from scanqc.app.archive import extract_zip
    from scanqc.app.odometry_out import odometry_folder
    from scanqc.app.requests import OdometryRequest
    from scanqc.registration import PointCloud

    tag = uuid.uuid4().hex[:8]
    folder = (
        path
        if path.is_dir()
        else extract_zip(path, ws.dir / f"{tag}-frames", max_bytes=4 * ws.app.max_upload_bytes, kind="frames")
    )
    result, summ = odometry_folder(
        folder, ws.dir / f"{tag}-odometry", config=OdometryRequest().to_config(), on_progress=ws.say
    )
    if summ["status"] == "ok" and len(result.map_points):
        item = ws.add_geometry(PointCloud(result.map_points, name="map"), name=f"{Path(name).stem}-map", kind="map")
        draw(ws, result, item)
        ws.frame_view([item])
    loops, flagged = len(summ["loop_closures"]), len(summ["flagged"])
    ws.notify(
        "Odometry " + summ["status"],
        f"{summ['reason']}; {len(summ['keyframes'])} keyframes, {loops} loop closure(s), {flagged} flagged frame(s)"
        + (f", {summ['deskewed_frames']} deskewed" if summ.get("deskewed_frames") else "")
        + (f", {summ['frames_per_second']:.1f} frames/s" if summ.get("frames_per_second") else ""),
        error=summ["status"] != "ok",
    )


def draw(ws, result, item) -> None:
    """The trajectory as line segments, the keyframes as yellow points, each loop closure as a line and a label,
    and each flagged frame (its pose the prediction) labelled with its reason, in the view's frame."""
    scene, o = ws.client.scene, ws.state.world_origin
    P = result.poses[:, :3, 3] - o
    nodes = getattr(ws, "sequence_nodes", [])
    for nd in nodes:
        nd.remove()
    seg = np.stack([P[:-1], P[1:]], axis=1).astype(np.float32)
    nodes = [scene.add_line_segments("/sequence/trajectory", seg, colors=TRAJECTORY, line_width=3.0)]
    for k, c in enumerate(result.loop_closures):
        a, b = P[c["frame"]], P[c["with_frame"]]
        nodes.append(
            scene.add_line_segments(f"/sequence/loop{k}", np.array([[a, b]], np.float32), colors=LOOP, line_width=5.0)
        )
        nodes.append(scene.add_label(f"/sequence/loop{k}/label", f"loop {c['frame']} -> {c['with_frame']}", position=a))
    if result.keyframes:
        K = P[np.asarray(result.keyframes)].astype(np.float32)
        nodes.append(scene.add_point_cloud("/sequence/keyframes", K, colors=KEYFRAME, point_size=0.3))
    at = {n: i for i, n in enumerate(result.names)}
    for k, (name, why) in enumerate(list(result.flagged.items())[:50]):  # (a run of hundreds says so in the note)
        pos = P[at[name]] if name in at else P[-1]
        nodes.append(scene.add_label(f"/sequence/flagged{k}", f"flagged {name}: {why}", position=pos))
        nodes.append(
            scene.add_point_cloud(
                f"/sequence/flagged{k}/at", pos[None].astype(np.float32), colors=FLAGGED, point_size=1.5
            )
        )
    ws.sequence_nodes = nodes
    item.visible = True
