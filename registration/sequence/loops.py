"""Loop closure for LiDAR odometry: keyframes carry a Scan Context (Kim and Kim 2018: the local map's highest
point in each of 20 rings x 60 sectors about the sensor) and a coarse copy of their local map; a keyframe
that comes back to an old place is found by its ring key (rotation-invariant) and the Scan Context distance
at the best column shift, then verified by our global registration and its trust checks; the keyframes'
pose graph (odometry edges and the verified loops, our sparse Gauss-Newton) then moves every frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.sequence.spill import Spill

RINGS, SECTORS = 20, 60
SC_MATCH = 0.45  # at most this Scan Context distance (0: the same place) to try a verification (the
# local maps of the two visits differ in what the sensor had seen before: 0.37 at the simulated loop's end)
MIN_FITNESS = 0.3
MIN_GAP = 30  # keyframes between a keyframe and a loop candidate (not its own recent past)
NEAR, DRIFT = 10.0, 0.05  # a candidate lies within 10 m, or 5 % of the path since, of where odometry puts it:
# a town's streets look alike, and Scan Context alone matched places 150 m apart on the simulated loop


def scan_context(P: NDArray, max_range: float) -> NDArray[np.float64]:
    """(RINGS, SECTORS): the highest point (above the lowest) of each ring x sector bin of points in the
    sensor's frame; 0 where a bin is empty."""
    r = np.hypot(P[:, 0], P[:, 1])
    ok = r < max_range
    ring = np.minimum((r[ok] / max_range * RINGS).astype(int), RINGS - 1)
    sector = ((np.arctan2(P[ok, 1], P[ok, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(int) % SECTORS
    z = P[ok, 2] - (P[ok, 2].min() if ok.any() else 0.0)
    sc = np.zeros((RINGS, SECTORS))
    np.maximum.at(sc, (ring, sector), z)
    return sc


def sc_distance(a: NDArray, b: NDArray) -> tuple[float, int]:
    """(distance, shift): the mean over sectors of 1 - cosine of the columns, at the best column shift."""
    na, nb = np.linalg.norm(a, axis=0), np.linalg.norm(b, axis=0)
    best, shift = 1.0, 0
    for s in range(SECTORS):
        bs, ns = np.roll(b, s, axis=1), np.roll(nb, s)
        both = (na > 0) & (ns > 0)
        if not both.any():
            continue
        d = 1.0 - float(np.mean(np.einsum("ij,ij->j", a[:, both], bs[:, both]) / (na[both] * ns[both])))
        if d < best:
            best, shift = d, s
    return best, shift


@dataclass
class Keyframe:
    frame: int
    pose: NDArray[np.float64]
    context: NDArray[np.float32]
    ring_key: NDArray[np.float64]
    cloud: NDArray[np.float32] | None  # its local map, coarse, in its own sensor frame (None: on disk)
    travelled: float = 0.0  # path length from the first frame


@dataclass
class Loops:
    """The keyframes and the loops found among them."""

    max_range: float
    keyframes: list[Keyframe] = field(default_factory=list)
    closures: list[dict] = field(default_factory=list)
    spill: Spill = field(default_factory=Spill)

    def add(self, frame: int, pose: NDArray, local_world: NDArray, voxel: float, travelled: float) -> None:
        kf = self._keyframe(frame, pose, local_world, voxel, travelled)
        match = self._candidate(kf)
        if match is not None:
            self._verify(kf, *match)
        self._keep(len(self.keyframes), kf)
        self.keyframes.append(kf)

    def renew_first(self, pose: NDArray, local_world: NDArray, voxel: float) -> None:
        """The first keyframe's map again (its frame deskewed once the motion was known)."""
        if self.keyframes and self.keyframes[0].frame == 0:
            self.keyframes[0] = self._keyframe(0, pose, local_world, voxel, 0.0)
            self._keep(0, self.keyframes[0])

    def _keep(self, i: int, kf: Keyframe) -> None:
        if kf.cloud is not None:
            self.spill.put(i, kf.cloud)
            kf.cloud = None

    def cloud(self, i: int) -> NDArray[np.float64]:
        """Keyframe i's map (sensor frame)."""
        return self.spill.get(i).astype(np.float64)

    def _keyframe(self, frame: int, pose: NDArray, local_world: NDArray, voxel: float, travelled: float):
        inv = np.linalg.inv(pose)
        L = local_world @ inv[:3, :3].T + inv[:3, 3]  # (thinned by the caller: one point a half voxel)
        sc = scan_context(L, self.max_range)
        return Keyframe(frame, pose.copy(), sc.astype(np.float32), sc.mean(axis=1), L.astype(np.float32), travelled)

    def _candidate(self, kf: Keyframe):
        old = [
            i
            for i, k in enumerate(self.keyframes[: max(0, len(self.keyframes) - MIN_GAP)])
            if np.linalg.norm(k.pose[:3, 3] - kf.pose[:3, 3]) <= max(NEAR, DRIFT * (kf.travelled - k.travelled))
        ]
        if not old:
            return None
        keys = np.array([self.keyframes[i].ring_key for i in old])
        near = [old[j] for j in np.argsort(np.linalg.norm(keys - kf.ring_key, axis=1))[:5]]
        scored = [(sc_distance(kf.context, self.keyframes[i].context), i) for i in near]
        (d, shift), i = min(scored, key=lambda x: x[0][0])
        return (i, d, shift) if d <= SC_MATCH else None

    def _verify(self, kf: Keyframe, i: int, d: float, shift: int) -> None:
        """Our registration of this keyframe's local map onto the candidate's, from the Scan Context's yaw;
        kept only when it is trusted and most of the map lies on the other."""
        from scanqc.registration.pairwise.pipeline import align

        yaw = -2 * np.pi * shift / SECTORS
        T0 = np.eye(4)
        T0[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        odo = np.linalg.inv(self.keyframes[i].pose) @ kf.pose
        T0[:3, 3] = odo[:3, 3]  # (the translation odometry gives, the yaw Scan Context gives)
        mine = np.zeros((0, 3)) if kf.cloud is None else kf.cloud.astype(np.float64)  # (not spilled yet: its own)
        res = align(mine, self.cloud(i), seed=0, T_init=T0)
        info = {"keyframe": len(self.keyframes), "frame": kf.frame, "with_frame": self.keyframes[i].frame}
        info |= {"scan_context": round(d, 4), "fitness": float(res.fitness), "rmse": float(res.inlier_rmse)}
        T = np.asarray(res.T_target_source)
        odo = np.linalg.inv(self.keyframes[i].pose) @ kf.pose  # where odometry puts the new one in the old frame
        gap = float(np.linalg.norm(T[:3, 3] - odo[:3, 3]))
        info["odometry_gap"] = gap
        if (
            res.ok
            and res.fitness >= MIN_FITNESS
            and gap <= max(NEAR, DRIFT * (kf.travelled - self.keyframes[i].travelled))
        ):
            info["T_old_new"] = T.tolist()
            info["index"] = i
            self.closures.append(info)


def optimise(poses: NDArray, loops: Loops) -> NDArray[np.float64]:
    """Every frame's pose after the keyframes' pose graph (odometry edges and the loops,
    :func:`.posegraph.optimise_graph`: sparse, so a long sequence's graph costs its edges, not their square) is
    optimised: a frame moves with the keyframe before it."""
    if not loops.closures:
        return poses
    from scanqc.registration.sequence.posegraph import optimise_graph

    kfs = loops.keyframes
    K = np.array([k.pose for k in kfs])
    chain = np.c_[np.arange(len(kfs) - 1), np.arange(1, len(kfs))]
    loop_edges = np.array([[c["index"], c["keyframe"]] for c in loops.closures], np.int64)
    measured = np.r_[
        np.einsum("nab,nbc->nac", np.linalg.inv(K[:-1]), K[1:]),
        np.array([np.asarray(c["T_old_new"]) for c in loops.closures]).reshape(-1, 4, 4),
    ]
    is_loop = np.r_[np.zeros(len(chain), bool), np.ones(len(loop_edges), bool)]
    G = optimise_graph(K, np.r_[chain, loop_edges], measured, is_loop)
    out = poses.copy()
    starts = [k.frame for k in kfs]
    for f in range(len(poses)):
        k = int(np.searchsorted(starts, f, side="right")) - 1
        if k < 0:
            continue
        out[f] = G[k] @ np.linalg.inv(kfs[k].pose) @ poses[f]
    return out
