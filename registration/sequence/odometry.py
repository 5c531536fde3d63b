"""LiDAR odometry: each frame registered to a local map of the frames before it, as KISS-ICP does it (Vizzo et
al. 2023), with point-to-plane residuals: each sweep deskewed by its per-point times where the frames carry
them, a constant-velocity prediction, robust ICP (Geman-McClure weights) against a voxel map around the sensor
(at most ``per_voxel`` points a voxel, voxels beyond ``max_range`` of the sensor dropped: memory follows the
local map, not the sequence), the correspondence threshold adapted from how far the ICP had to correct the
prediction. A frame that cannot be trusted (too few points, too few of them on the map) keeps the prediction
and is flagged, with its reason; the run goes on."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError
from scanqc.registration.sequence.deskew import deskew, sweep_fraction
from scanqc.registration.sequence.frames import Frame, voxel_subset
from scanqc.registration.sequence.spill import MapFrames

Progress = Callable[[str, float, str], None]
MIN_POINTS = 100  # a frame with fewer usable points is not registered (flagged, the prediction kept)
MIN_FITNESS = 0.3  # share of the frame's points with a map point within the threshold
SHARE_DROP = 0.8  # a share under this part of the recent median: the prediction was off, ICP tries wider


@dataclass(frozen=True)
class OdometryConfig:
    """``voxel``: the map's voxel (default: max_range / 100, KISS-ICP's); ranges in the frames' unit."""

    voxel: float | None = None
    max_range: float = 100.0
    min_range: float = 1.0
    per_voxel: int = 20
    initial_threshold: float = 2.0
    min_motion: float = 0.1
    max_iterations: int = 50
    loop_closure: bool = True
    keyframe_distance: float = 5.0  # a keyframe (a loop-closure candidate) every this far along the path
    deskew: bool = True  # frames with per-point times moved to their mid-sweep pose (constant velocity)
    map_every: int = 5  # every this many frames go into the output map (0: no map; memory then stays flat)

    def __post_init__(self) -> None:
        for name in ("max_range", "min_range", "initial_threshold", "min_motion"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ParameterError(f"{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.map_every, int) and self.map_every >= 0):
            raise ParameterError(f"map_every must be a whole number >= 0, got {self.map_every!r}")
        if not self.max_range > self.min_range:
            raise ParameterError("max_range must be above min_range")
        if self.voxel is not None and not (np.isfinite(self.voxel) and 0 < self.voxel <= self.max_range):
            raise ParameterError(f"voxel must be positive and at most max_range, got {self.voxel!r}")

    @property
    def map_voxel(self) -> float:
        return self.voxel or self.max_range / 100.0


class LocalMap:
    """World points in voxels, at most ``per_voxel`` each (the first kept), near the sensor only: a compiled voxel
    map (:class:`scanqc.registration.kernels.voxels.VoxelMap`), grouped by voxel, so a frame merges in in one pass
    and the map is searched with its voxels as the cells, without a grid built again (the sorted map's insert and
    the grid's build took 15 of a frame's 42 ms)."""

    def __init__(self, voxel: float, per_voxel: int) -> None:
        from scanqc.registration.kernels.voxels import VoxelMap

        self.voxel, self.per_voxel = voxel, per_voxel
        self._map = VoxelMap(voxel, per_voxel)

    @property
    def points(self) -> NDArray:
        return self._map.points

    def thinned(self) -> NDArray:
        """The map thinned to its first point in each half-voxel (a keyframe's copy for loop closure: one a voxel
        put the loops' registration 4-6 cm off on the simulated skewed loop, one a half voxel 2-4 cm)."""
        return self._map.points[self._map.halves()]

    def add(self, P: NDArray, origin: NDArray, max_range: float) -> None:
        if not self._map.add(P, origin, max_range):
            raise ParameterError(
                f"the sequence reaches over {1 << 20} voxels ({(1 << 20) * self.voxel:.0f} units) from its first "
                "frame: set a larger voxel"
            )

    def grid(self):
        """The map searchable by :func:`scanqc.registration.kernels.cells.nearest`, its voxels as the cells
        (a search out to a distance d takes ceil(d / voxel) rings)."""
        return self._map.grid()


@dataclass(frozen=True, eq=False)
class OdometryResult:
    poses: NDArray[np.float64]  # (N, 4, 4) T_world_sensor, the first frame the identity
    names: tuple[str, ...]
    flagged: dict = field(default_factory=dict)  # frame name -> why its pose is the prediction
    skipped: dict = field(default_factory=dict)  # frame name -> why it could not be read
    seconds: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # registration time a frame
    map_points: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    map_intensity: NDArray[np.float32] | None = None
    config: OdometryConfig = field(default_factory=OdometryConfig)
    keyframes: list = field(default_factory=list)  # frame index of each keyframe
    loop_closures: list = field(default_factory=list)  # the verified loops with their figures
    deskewed: int = 0  # frames whose points were motion-compensated by their per-point times
    stamps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # seconds a frame, NaN where none

    @property
    def ok(self) -> bool:
        return len(self.names) >= 2 and len(self.flagged) < 0.5 * len(self.names)

    def to_dict(self) -> dict:
        s = self.seconds
        return {
            "status": "ok" if self.ok else "failed",
            "frames": len(self.names),
            "flagged": dict(self.flagged),
            "skipped": dict(self.skipped),
            "seconds_per_frame": {"mean": float(s.mean()), "max": float(s.max())} if len(s) else None,
            "frames_per_second": float(len(s) / s.sum()) if len(s) and s.sum() > 0 else None,
            "map_points": len(self.map_points),
            "voxel": self.config.map_voxel,
            "keyframes": list(self.keyframes),
            "deskewed_frames": self.deskewed,
            "loop_closures": [{k: v for k, v in c.items() if k != "index"} for c in self.loop_closures],
        }


def _gm_weights(r: NDArray, k: float) -> NDArray:
    """Geman-McClure IRLS weights (KISS-ICP's kernel)."""
    return (k * k) / (k + r * r) ** 2


def register(
    source: NDArray, normals: NDArray, grid, T0: NDArray, threshold: float, iterations: int, rings: int = 1
) -> tuple[NDArray, float]:
    """Robust ICP of ``source`` (sensor frame, with its own normals) against the map's grid from pose T0, the
    residual along the source's normal (a plane through each frame point: the ground's scan rings, which move
    with the sensor, then pull no point toward its own ring on the map): (pose, share of the source with a map
    point within the threshold at the end)."""
    from scanqc.registration.icp.core import plane_step
    from scanqc.registration.kernels.cells import nearest

    T = T0.copy()
    share = 0.0
    for _ in range(iterations):
        P = source @ T[:3, :3].T + T[:3, 3]
        d2, idx = nearest(grid, P, rings=rings, bound=threshold)
        ok = idx >= 0
        share = float(ok.mean())
        if ok.sum() < 6:
            break
        Q, n = grid_points(grid, idx[ok]), normals[ok] @ T[:3, :3].T
        r = np.einsum("ij,ij->i", P[ok] - Q, n)
        c = P[ok].mean(axis=0)
        dT = plane_step(P[ok] - c, Q - c, n, _gm_weights(r, threshold / 3.0))
        dT[:3, 3] += c - dT[:3, :3] @ c
        T = dT @ T
        if np.linalg.norm(dT[:3, 3]) < 1e-4 and abs(np.trace(dT[:3, :3]) - 3.0) < 1e-8:
            break
    return T, share


def grid_points(grid, idx: NDArray) -> NDArray:
    """The map points at the grid's input rows ``idx``."""
    return grid._input[idx]


class Threshold:
    """KISS-ICP's adaptive correspondence threshold: three sigmas of the corrections ICP made to the
    prediction (a correction's size: its translation plus its rotation at max_range), once the sensor moved."""

    def __init__(self, config: OdometryConfig) -> None:
        self.c = config
        self.sum2, self.n = 0.0, 0

    def value(self) -> float:
        return 3.0 * np.sqrt(self.sum2 / self.n) if self.n else self.c.initial_threshold

    def update(self, correction: NDArray, motion: NDArray) -> None:
        angle = np.arccos(np.clip((np.trace(correction[:3, :3]) - 1) / 2, -1, 1))
        dev = np.linalg.norm(correction[:3, 3]) + 2.0 * self.c.max_range * np.sin(angle / 2)
        if np.linalg.norm(motion[:3, 3]) > self.c.min_motion:
            self.sum2 += dev * dev
            self.n += 1


def odometry(
    frames: Iterable[Frame],
    *,
    config: OdometryConfig | None = None,
    on_progress: Progress | None = None,
    total: int = 0,
) -> OdometryResult:
    """The poses of a sequence's frames, each registered to the local map of those before it."""
    c = config or OdometryConfig()
    from scanqc.registration.sequence.loops import Loops, optimise

    v = c.map_voxel
    local, thr, loops = LocalMap(v, c.per_voxel), Threshold(c), Loops(c.max_range)
    last_key, travelled = None, 0.0
    poses: list[NDArray] = []
    names: list[str] = []
    flagged: dict[str, str] = {}
    secs: list[float] = []
    stamps: list[float | None] = []
    out = MapFrames()
    deskewed, first = 0, None
    shares: list[float] = []
    for k, f in enumerate(frames):
        t0 = time.perf_counter()
        P, times, inten = _usable(f, c)
        prev = poses[-1] if poses else np.eye(4)
        motion = np.linalg.inv(poses[-2]) @ poses[-1] if len(poses) >= 2 else np.eye(4)
        timed = c.deskew and times is not None and sweep_fraction(times) is not None  # (times that span a sweep)
        seen = deskew(P, times, motion) if timed and len(poses) >= 2 else P  # as registered
        source = seen[voxel_subset(seen, 1.5 * v)] if len(seen) else seen
        pred = prev @ _scaled(motion, _ratio(stamps, f.stamp))
        usual = float(np.median(shares[-20:])) if shares else 0.0
        T, why, share = (np.eye(4), None, 0.0) if not poses else _track(source, local, thr, pred, motion, c, usual)
        if poses and not why:
            shares.append(share)
        if why:
            flagged[f.name] = why
        if timed and poses and not why:  # on the map as it was seen over its own motion, not the last one
            seen = deskew(P, times, np.linalg.inv(prev) @ T)
        if timed and len(poses) == 1 and first is not None:  # frame 0's motion known only now: its map again
            local, P0 = LocalMap(v, c.per_voxel), deskew(first[0], first[1], T)
            local.add(P0 @ prev[:3, :3].T + prev[:3, 3], prev[:3, 3], c.max_range)
            out.renew(0, P0[voxel_subset(first[0], v)])  # (the rows its intensities were kept for)
            loops.renew_first(prev, local.thinned(), v)
        deskewed += int(timed)
        if k == 0 and timed and len(P):
            first = (P, times)
        if len(seen):
            local.add(seen @ T[:3, :3].T + T[:3, 3], T[:3, 3], c.max_range)
            if c.map_every and k % c.map_every == 0:  # (kept in the sensor's frame: placed with the final poses)
                coarse = voxel_subset(seen, v)  # one a map voxel (~30,000 points a frame at 80 m: on disk)
                out.add(k, seen[coarse], None if inten is None else inten[coarse])
        travelled += float(np.linalg.norm(T[:3, 3] - prev[:3, 3])) if poses else 0.0
        if c.loop_closure and (last_key is None or np.linalg.norm(T[:3, 3] - last_key) >= c.keyframe_distance):
            loops.add(k, T, local.thinned(), v, travelled)
            last_key = T[:3, 3].copy()
        poses.append(T)
        names.append(f.name)
        stamps.append(f.stamp)
        secs.append(time.perf_counter() - t0)
        if on_progress is not None:
            on_progress("odometry", min(0.95, (k + 1) / max(total, k + 1)), f"frame {k + 1}: {f.name}")
    final = optimise(np.asarray(poses).reshape(-1, 4, 4), loops)
    M, I = out.build(final, v)
    kf = [kk.frame for kk in loops.keyframes]
    times = np.array([np.nan if t is None else t for t in stamps], np.float64)
    return OdometryResult(
        final, tuple(names), flagged, {}, np.asarray(secs), M, I, c, kf, loops.closures, deskewed, times
    )


def _usable(f: Frame, c: OdometryConfig) -> tuple[NDArray, NDArray | None, NDArray | None]:
    """The frame's points within range, thinned to half a map voxel (the first point of each), with their
    times and intensities (None where the frame has none)."""
    r = np.linalg.norm(f.points, axis=1)
    keep = np.flatnonzero((r >= c.min_range) & (r <= c.max_range))
    if len(keep):
        keep = keep[voxel_subset(f.points[keep], 0.5 * c.map_voxel)]
    pick = lambda a: None if a is None else a[keep]  # noqa: E731
    return f.points[keep], pick(f.times), pick(f.intensity)


def _track(source: NDArray, local: LocalMap, thr: Threshold, pred: NDArray, motion: NDArray, c: OdometryConfig, usual):
    """(pose, why it cannot be trusted or None, share of the points on the map) of a frame registered to the local
    map from the prediction. Where fewer points than usual found the map (under 80 % of the recent median share:
    a turn begun or a brake the constant velocity missed, and ICP settled short of it), ICP runs again from a
    threshold three times wider, then at the usual one, and the better of the two is kept; under 30 % even then,
    the prediction is kept and the reason said."""
    if len(source) < MIN_POINTS:
        return pred, f"{len(source)} usable points (at least {MIN_POINTS})", 0.0
    v, tau = c.map_voxel, thr.value()
    N, grid = _normals(source, v), _grid(local)
    T, share = register(source, N, grid, pred, tau, c.max_iterations, _rings(tau, v))
    if share < max(MIN_FITNESS, SHARE_DROP * usual):
        wide = max(c.initial_threshold, 3.0 * tau)
        Tw, _ = register(source, N, grid, pred, wide, c.max_iterations, _rings(wide, v))
        Tr, again = register(source, N, grid, Tw, tau, c.max_iterations, _rings(tau, v))
        if again > share:
            T, share = Tr, again
    if share < MIN_FITNESS:
        return pred, f"{100 * share:.0f} % of its points on the map (at least {100 * MIN_FITNESS:.0f} %)", share
    thr.update(np.linalg.inv(pred) @ T, motion)
    return T, None, share


def _ratio(stamps: list, now: float | None) -> float:
    """How many of the last motion's time spans this frame is after the last one (1 without time stamps:
    a frame a step)."""
    if now is None or len(stamps) < 2 or stamps[-1] is None or stamps[-2] is None:
        return 1.0
    last = stamps[-1] - stamps[-2]
    return float(np.clip((now - stamps[-1]) / last, 0.0, 10.0)) if last > 0 else 1.0


def _scaled(motion: NDArray, k: float) -> NDArray:
    """The motion k times over (its rotation vector and translation scaled): a constant velocity."""
    if k == 1.0:
        return motion
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(k * Rotation.from_matrix(motion[:3, :3]).as_rotvec()).as_matrix()
    out[:3, 3] = k * motion[:3, 3]
    return out


def _normals(P: NDArray, voxel: float) -> NDArray:
    """Each source point's normal from its 12 nearest source points (NaN-free: an isolated point gets +z)."""
    from scanqc.registration.cloud.normals import estimate_normals

    N = estimate_normals(np.ascontiguousarray(P), None, max_nn=12)
    return np.nan_to_num(N, nan=0.0)


def _grid(local: LocalMap):
    g = local.grid()
    g._input = local.points  # the rows nearest() returns index these
    return g


def _rings(distance: float, voxel: float) -> int:
    """Rings of voxels a search out to ``distance`` needs."""
    return max(1, int(np.ceil(distance / voxel - 1e-9)))
