"""Motion compensation of a spinning LiDAR's sweep (deskewing): a sweep takes its time (0.1 s at 10 Hz), so a
moving sensor measures each point from another pose; with each point's time, every point is moved to where
the sensor saw it from at mid-sweep, assuming the sensor kept the last frame's motion (constant velocity,
as KISS-ICP does). Poses and motions are 4 x 4; ``exp``/``log`` are SE(3)'s, not a rotation and a translation
scaled apart (those differ by half the turn times the step: 5 cm in a 0.1 rad turn at 1 m a frame). The batch
``_logs`` / ``_exps`` serve the pose graph too."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def _hat(w: NDArray) -> NDArray:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    z = np.zeros(w.shape[:-1])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def _coefficients(theta: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """sin(t)/t, (1 - cos t)/t^2, (t - sin t)/t^3, by their series near 0."""
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    t2 = t * t
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t2)
    c = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (t - np.sin(t)) / (t2 * t))
    return a, b, c


def _logs(T: NDArray) -> NDArray:
    """(M, 6) twists (w, v) of (M, 4, 4) rigid motions."""
    from scipy.spatial.transform import Rotation

    w = Rotation.from_matrix(T[:, :3, :3]).as_rotvec()
    _, b, c = _coefficients(np.linalg.norm(w, axis=1))
    K = _hat(w)
    V = np.eye(3) + b[:, None, None] * K + c[:, None, None] * (K @ K)
    return np.c_[w, np.linalg.solve(V, T[:, :3, 3:])[..., 0]]


def _exps(xi: NDArray) -> NDArray:
    """(M, 4, 4) motions exp(xi) of (M, 6) twists (w, v)."""
    w, v = xi[:, :3], xi[:, 3:]
    a, b, c = _coefficients(np.linalg.norm(w, axis=1))
    K = _hat(w)
    KK = K @ K
    T = np.tile(np.eye(4), (len(xi), 1, 1))
    T[:, :3, :3] = np.eye(3) + a[:, None, None] * K + b[:, None, None] * KK
    T[:, :3, 3] = np.einsum("nij,nj->ni", np.eye(3) + b[:, None, None] * K + c[:, None, None] * KK, v)
    return T


def log(T: NDArray) -> NDArray:
    """The twist (w, v) of a rigid motion: T = exp(twist)."""
    return _logs(np.asarray(T, np.float64)[None])[0]


def exp_rotate(twist: NDArray, s: NDArray, P: NDArray) -> NDArray:
    """exp(s_i * twist) applied to each point P_i: (N, 3)."""
    w, v = s[:, None] * twist[:3], s[:, None] * twist[3:]
    theta = np.linalg.norm(w, axis=1)
    a, b, c = _coefficients(theta)
    wxp, wxv = np.cross(w, P), np.cross(w, v)
    rotated = P + a[:, None] * wxp + b[:, None] * np.cross(w, wxp)  # Rodrigues
    moved = v + b[:, None] * wxv + c[:, None] * np.cross(w, wxv)  # V(w) v
    return rotated + moved


def exp(twist: NDArray, s: float = 1.0) -> NDArray:
    """The 4 x 4 motion exp(s * twist)."""
    return _exps(s * np.asarray(twist, np.float64)[None])[0]


def sweep_fraction(times: NDArray) -> NDArray | None:
    """Each point's place in its sweep, 0 at the first point and 1 at the last; None where the times do not
    span one (all equal, or not finite)."""
    t = np.asarray(times, np.float64)
    if len(t) == 0 or not np.all(np.isfinite(t)):
        return None
    lo, hi = float(t.min()), float(t.max())
    return (t - lo) / (hi - lo) if hi > lo else None


def deskew(P: NDArray, times: NDArray | None, motion: NDArray) -> NDArray:
    """The sweep's points (sensor frame) moved to the sensor's mid-sweep pose, the sensor moving by
    ``motion`` (T_previous_current, one frame's worth) over the sweep; P unchanged where the times say nothing."""
    s = None if times is None else sweep_fraction(times)
    if s is None:
        return P
    return exp_rotate(log(motion), s - 0.5, P)
