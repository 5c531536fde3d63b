"""Trajectories: KITTI and TUM pose files, and a trajectory's error against a ground truth as evo and the
KITTI devkit compute it: the ATE (RMSE of the positions after the best rigid alignment, Umeyama without
scale) and KITTI's relative errors (translation % and rotation deg/m over path segments of 100-800 m, every
10th frame a start, or the lengths a shorter sequence allows: 10-80 % of its path)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError

KITTI_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
STEP = 10  # every 10th frame starts a segment (the devkit's step)


def read_kitti(path) -> NDArray[np.float64]:
    """(N, 4, 4) poses from a KITTI file: one row-major 3x4 matrix (12 numbers) a line."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read ({getattr(exc, 'strerror', None) or exc})", path=str(p)) from None
    rows = []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            v = np.array([float(x) for x in line.split()])
        except ValueError:
            raise InputError(f"line {k} is not 12 numbers", path=str(p)) from None
        if v.shape != (12,) or not np.all(np.isfinite(v)):
            raise InputError(f"line {k} has {v.size} values, not 12 finite numbers (a 3x4 pose)", path=str(p))
        rows.append(v)
    if not rows:
        raise InputError("no poses", path=str(p))
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = np.asarray(rows).reshape(-1, 3, 4)
    bad = np.abs(np.einsum("nij,nkj->nik", T[:, :3, :3], T[:, :3, :3]) - np.eye(3)).max(axis=(1, 2)) > 1e-3
    if bad.any():
        raise InputError(f"pose {int(np.argmax(bad)) + 1} is not a rotation (R R^T differs from I)", path=str(p))
    return T


def write_kitti(path, poses: NDArray) -> None:
    np.savetxt(path, np.asarray(poses)[:, :3, :].reshape(len(poses), 12), fmt="%.9e")


def write_tum(path, poses: NDArray, stamps: NDArray) -> None:
    """TUM: ``t x y z qx qy qz qw`` a line."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(poses)[:, :3, :3]).as_quat()  # x y z w
    np.savetxt(path, np.column_stack([stamps, np.asarray(poses)[:, :3, 3], q]), fmt="%.9f")


def _angle(R: NDArray) -> NDArray:
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def align_rigid(est: NDArray, gt: NDArray) -> NDArray[np.float64]:
    """The rigid motion (no scale) that best maps the estimated positions onto the true ones (Umeyama)."""
    a, b = est - est.mean(0), gt - gt.mean(0)
    U, _, Vt = np.linalg.svd(b.T @ a)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    T = np.eye(4)
    T[:3, :3] = U @ D @ Vt
    T[:3, 3] = gt.mean(0) - T[:3, :3] @ est.mean(0)
    return T


@dataclass(frozen=True)
class TrajectoryError:
    frames: int
    ate_rmse: float
    ate_mean: float
    ate_max: float
    translation_pct: float | None
    rotation_deg_per_m: float | None
    lengths: tuple[float, ...] = ()
    segments: int = 0
    path_length: float = 0.0
    alignment: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def to_dict(self) -> dict:
        return {
            "frames": self.frames,
            "ate": {"rmse": self.ate_rmse, "mean": self.ate_mean, "max": self.ate_max},
            "kitti": {
                "translation_pct": self.translation_pct,
                "rotation_deg_per_m": self.rotation_deg_per_m,
                "lengths": list(self.lengths),
                "segments": self.segments,
            },
            "path_length": self.path_length,
            "T_gt_estimate": self.alignment.tolist(),
        }


def segment_lengths(path_length: float) -> tuple[float, ...]:
    """KITTI's 100-800 m where the path is long enough for them, else 10 %, 20 %, ..., 80 % of the path."""
    if path_length >= KITTI_LENGTHS[-1] + 1.0:
        return KITTI_LENGTHS
    return tuple(float(f"{path_length * f:.3g}") for f in np.arange(1, 9) / 10.0)


def relative_errors(est: NDArray, gt: NDArray, lengths) -> tuple[float | None, float | None, int]:
    """KITTI's mean translation (%) and rotation (deg/m) errors of the segments of the given path lengths."""
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    dist = np.r_[0.0, np.cumsum(steps)]
    t_err, r_err = [], []
    for i in range(0, len(gt), STEP):
        for L in lengths:
            j = int(np.searchsorted(dist, dist[i] + L))
            if j >= len(gt):
                continue
            rel_gt = np.linalg.inv(gt[i]) @ gt[j]
            rel_est = np.linalg.inv(est[i]) @ est[j]
            E = np.linalg.inv(rel_est) @ rel_gt
            t_err.append(np.linalg.norm(E[:3, 3]) / L)
            r_err.append(_angle(E[:3, :3]) / L)
    if not t_err:
        return None, None, 0
    return 100.0 * float(np.mean(t_err)), float(np.degrees(np.mean(r_err))), len(t_err)


def trajectory_error(est: NDArray, gt: NDArray) -> TrajectoryError:
    """The error of ``est`` against ``gt`` ((N, 4, 4) each, frame by frame)."""
    est, gt = np.asarray(est, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if est.shape != gt.shape or est.ndim != 3 or est.shape[1:] != (4, 4):
        raise InputError(f"the estimate has {len(est)} poses and the ground truth {len(gt)}: they must match")
    if len(est) < 2:
        raise InputError("a trajectory error needs at least 2 poses")
    A = align_rigid(est[:, :3, 3], gt[:, :3, 3])
    moved = np.einsum("ij,njk->nik", A, est)
    e = np.linalg.norm(moved[:, :3, 3] - gt[:, :3, 3], axis=1)
    path = float(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum())
    lengths = segment_lengths(path) if path > 0 else ()
    t_pct, r_deg, n = relative_errors(est, gt, lengths) if lengths else (None, None, 0)
    return TrajectoryError(
        len(est),
        float(np.sqrt(np.mean(e * e))),
        float(e.mean()),
        float(e.max()),
        t_pct,
        r_deg,
        lengths,
        n,
        path,
        A,
    )
