"""RGB-D frames: a colour image and a depth image to a coloured point cloud (camera frame).

Depth images are 16-bit PNGs holding depth x ``depth_scale`` (TUM: 5000 per metre, Redwood and
Open3D: 1000); 0 means no measurement. ``K`` is the 3 x 3 pinhole matrix (fx, fy, cx, cy). Points
come out in metres, in the camera frame (x right, y down, z forward).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError, ParameterError
from scanqc.registration.geometry import PointCloud


def _image(path: Path, *, depth: bool) -> NDArray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            a = np.asarray(im)
    except (OSError, UnidentifiedImageError) as exc:
        raise InputError(f"cannot read the image ({exc})", path=str(path)) from None
    if depth and (a.ndim != 2 or a.dtype.kind not in "ui"):
        raise InputError(f"a depth image must be one 16-bit channel, got {a.dtype} {a.shape}", path=str(path))
    return a


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> NDArray[np.float64]:
    for name, v in (("fx", fx), ("fy", fy)):
        if not np.isfinite(v) or v <= 0:
            raise ParameterError(f"{name} must be a positive focal length in pixels, got {v!r}")
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def backproject(
    color: NDArray | None,
    depth: NDArray,
    K: NDArray,
    *,
    depth_scale: float = 1000.0,
    max_depth: float = 4.0,
    stride: int = 1,
    name: str = "",
) -> PointCloud:
    """The depth image's valid pixels (0 < z <= ``max_depth`` metres) as points, every ``stride``-th
    pixel in both directions, with the colour image's colours when given (same size)."""
    if not depth_scale > 0:
        raise ParameterError(f"depth_scale must be > 0, got {depth_scale!r}")
    z = depth[::stride, ::stride].astype(np.float64) / depth_scale
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    ok = (z > 0) & (z <= max_depth)
    if not ok.any():
        raise InputError("the depth image holds no valid depth", path=name or None)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    zz = z[ok]
    P = np.column_stack([(u[ok] - cx) * zz / fx, (v[ok] - cy) * zz / fy, zz])
    C = None
    if color is not None:
        if color.shape[:2] != depth.shape:
            raise InputError(
                f"colour {color.shape[:2]} and depth {depth.shape} images differ in size", path=name or None
            )
        rgb = (
            color[::stride, ::stride][..., :3]
            if color.ndim == 3
            else np.repeat(color[::stride, ::stride, None], 3, axis=2)
        )
        C = rgb[ok].astype(np.float64) / (255.0 if rgb.dtype == np.uint8 else float(np.iinfo(rgb.dtype).max))
    return PointCloud(P, C, None, name)


def read_frame(
    color_path: Path | None,
    depth_path: Path,
    K: NDArray,
    *,
    depth_scale: float = 1000.0,
    max_depth: float = 4.0,
    stride: int = 1,
) -> PointCloud:
    """One RGB-D frame from its image files (see :func:`backproject`)."""
    depth = _image(Path(depth_path), depth=True)
    color = _image(Path(color_path), depth=False) if color_path is not None else None
    return backproject(
        color, depth, K, depth_scale=depth_scale, max_depth=max_depth, stride=stride, name=Path(depth_path).name
    )
