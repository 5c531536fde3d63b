"""A LiDAR sequence's frames from a folder, in name order: KITTI ``.bin`` (float32 x y z intensity) or any
point file ScanQC reads (PCD, PLY, LAS/LAZ), one file a frame, all of one format, with each point's time where
the file has one (a PLY or PCD field ``t``, ``time``, ``timestamp``, ...; LAS's GPS time). NaN and zero points
are dropped; a frame that cannot be read is reported and skipped, never the end of the run."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError

FORMATS = (".bin", ".pcd", ".ply", ".las", ".laz", ".xyz", ".txt")


@dataclass(frozen=True)
class Frame:
    name: str
    points: NDArray[np.float64]  # (N, 3), the sensor's frame
    intensity: NDArray[np.float32] | None
    stamp: float | None = None  # seconds, where the input says (a bag's message time)
    times: NDArray[np.float64] | None = None  # each point's time in the sweep (any unit), where the file has one


def list_frames(folder) -> list[Path]:
    """The frame files of ``folder`` in name order; refused when there are none or of mixed formats."""
    d = Path(folder)
    if not d.is_dir():
        raise InputError("not a folder of frames", path=str(d))
    files = sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in FORMATS)
    if not files:
        raise InputError(f"no frames ({', '.join(FORMATS)} files) in the folder", path=str(d))
    kinds = sorted({p.suffix.lower() for p in files})
    if len(kinds) > 1:
        raise InputError(f"frames of mixed formats ({', '.join(kinds)}): one format a sequence", path=str(d))
    return files


def read_frame(path: Path) -> Frame:
    """One frame, its NaN and all-zero points dropped (InputError when it cannot be read)."""
    if path.suffix.lower() == ".bin":
        raw = np.fromfile(path, dtype=np.float32)
        if raw.size % 4:
            raise InputError(
                f"{raw.size * 4} bytes is not a whole number of KITTI points (16 bytes each)", path=str(path)
            )
        raw = raw.reshape(-1, 4)
        P, inten, times = raw[:, :3].astype(np.float64), raw[:, 3].copy(), None
    else:
        from scanqc.registration.io import load_points

        cloud = load_points(path)
        P, inten, times = cloud.points, cloud.meta.get("intensity"), cloud.meta.get("times")
        inten = inten if inten is not None and len(inten) == len(P) else None
    keep = np.all(np.isfinite(P), axis=1) & np.any(P != 0.0, axis=1)
    pick = lambda a: None if a is None else a[keep]  # noqa: E731
    return Frame(path.name, P[keep], pick(inten), times=pick(times))


def frames(files: list[Path], skipped: dict[str, str]) -> Iterator[Frame]:
    """The frames one at a time (a sequence is never held whole); unreadable ones go into ``skipped``."""
    for f in files:
        try:
            yield read_frame(f)
        except (InputError, OSError, ValueError) as exc:
            skipped[f.name] = getattr(exc, "reason", None) or str(exc)


def voxel_subset(P: NDArray, voxel: float) -> NDArray[np.int64]:
    """Indices of the first point in each voxel (in the points' order): hashed, O(N) (``np.unique`` of the keys
    sorted them: 1.4 against 0.25 ms on a 65,000-point frame)."""
    from scanqc.registration.kernels.voxels import first_in_voxel

    return first_in_voxel(P, voxel)
