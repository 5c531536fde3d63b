"""LiDAR frames from a ROS 1 bag or a ROS 2 bag folder, read with the pure-Python ``rosbags``: the
``sensor_msgs/PointCloud2`` messages of one topic, in time order, each decoded from its fields (x, y, z and,
when present, intensity), NaN and zero points dropped. A message that cannot be decoded is skipped and said."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.sequence.frames import Frame

POINTCLOUD2 = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}  # PointField's datatypes


def is_bag(path) -> bool:
    p = Path(path)
    return p.suffix.lower() in (".bag", ".mcap", ".db3") or (p.is_dir() and (p / "metadata.yaml").exists())


def _reader(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = path.parent if path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").exists() else path
    return AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def topics(path) -> dict[str, str]:
    """Topic -> message type of every connection in the bag."""
    try:
        with _reader(Path(path)) as r:
            return {c.topic: c.msgtype for c in r.connections}
    except Exception as exc:  # rosbags raises its own errors for every kind of unreadable bag
        raise InputError(f"not a readable ROS bag ({type(exc).__name__}: {exc})", path=str(path)) from None


def choose_topic(path, topic: str | None) -> str:
    """The topic asked for (it must be a PointCloud2 one), or the bag's only PointCloud2 topic."""
    found = topics(path)
    clouds = sorted(t for t, m in found.items() if m in POINTCLOUD2)
    if topic is None:
        if len(clouds) != 1:
            raise InputError(
                f"say --topic: the bag has {len(clouds)} PointCloud2 topics ({', '.join(clouds)})", path=str(path)
            )
        return clouds[0]
    if topic not in found:
        raise InputError(
            f"no topic {topic} in the bag (PointCloud2 topics: {', '.join(clouds) or 'none'})", path=str(path)
        )
    if topic not in clouds:
        raise InputError(f"topic {topic} holds {found[topic]}, not sensor_msgs/PointCloud2", path=str(path))
    return topic


def decode(msg) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(points (N, 3) float64, intensity or None, per-point times or None) of a PointCloud2 message, NaN and
    zero points dropped."""
    from scanqc.registration.io.common import time_field

    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= set(fields):
        raise ValueError(f"fields {sorted(fields)}: no x, y, z")
    order = ">" if msg.is_bigendian else "<"
    tf = time_field(fields)
    names = [n for n in ("x", "y", "z", "intensity", tf) if n is not None and n in fields]
    dt = np.dtype(
        {
            "names": names,
            "formats": [order + DTYPES[fields[n].datatype] for n in names],
            "offsets": [fields[n].offset for n in names],
            "itemsize": msg.point_step,
        }
    )
    n = msg.width * msg.height
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < n * msg.point_step:
        raise ValueError(f"{data.size} bytes for {n} points of {msg.point_step}")
    rec = np.frombuffer(data[: n * msg.point_step].tobytes(), dtype=dt, count=n)
    P = np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(np.float64)
    keep = np.all(np.isfinite(P), axis=1) & np.any(P != 0.0, axis=1)
    inten = rec["intensity"].astype(np.float32)[keep] if "intensity" in names else None
    times = rec[tf].astype(np.float64)[keep] if tf is not None else None
    return P[keep], inten, times


def bag_frames(path, topic: str, skipped: dict[str, str]) -> Iterator[Frame]:
    """The topic's clouds one at a time (named by their time stamp, ns); undecodable ones into ``skipped``."""
    with _reader(Path(path)) as r:
        conns = [c for c in r.connections if c.topic == topic]
        for conn, t, raw in r.messages(connections=conns):
            name = f"{t:019d}"
            try:
                P, inten, times = decode(r.deserialize(raw, conn.msgtype))
            except Exception as exc:  # a corrupt message: said, the rest read
                skipped[name] = f"cannot decode the PointCloud2 ({type(exc).__name__}: {exc})"
                continue
            yield Frame(name, P, inten, t * 1e-9, times)


def count(path, topic: str) -> int:
    with _reader(Path(path)) as r:
        return sum(c.msgcount for c in r.connections if c.topic == topic)
