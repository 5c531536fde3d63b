"""Rigid-transform conventions, written once.

A transform is a (4, 4) float64 matrix named by its frames: ``T_target_source`` maps a point
expressed in the source frame into the target frame, ``p_t = R @ p_s + t``. Compose by frame
names: ``T_a_c = T_a_b @ T_b_c``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Points = NDArray[np.float64]  # (N, 3) float64, in the frame named by the variable
Transform = NDArray[np.float64]  # (4, 4) float64, T_to_from


def as_transform(T: ArrayLike, *, name: str = "transform") -> Transform:
    """Validate and return ``T`` as a (4, 4) float64 rigid transform."""
    from scanqc.registration.errors import ParameterError

    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4):
        raise ParameterError(f"{name} must be 4x4, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ParameterError(f"{name} contains NaN or infinite values")
    R = M[:3, :3]
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ParameterError(f"{name} last row must be [0, 0, 0, 1]")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ParameterError(f"{name} rotation block is not a proper rotation")
    return M


def make_transform(R: ArrayLike | None = None, t: ArrayLike | None = None) -> Transform:
    """Build a 4x4 from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=np.float64)
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def apply(T: Transform, points: Points) -> Points:
    """``p_target = apply(T_target_source, p_source)`` for (N, 3) points."""
    P = np.asarray(points, dtype=np.float64)
    out = P @ np.ascontiguousarray(T[:3, :3].T)
    out += T[:3, 3]  # in place: a second (N, 3) array costs more than the product on large clouds
    return out


def apply_in_place(T: Transform, points: NDArray, *, block: int = 1 << 18) -> NDArray:
    """:func:`apply` written over ``points`` itself (a writable float64 (N, 3) array, a view included); returns
    ``points``. No second array the size of the cloud: at ten million points that is 240 MB, and touching
    fresh pages costs more than the product itself. From
    ``block`` rows on (C-ordered or strided rows), one compiled pass on every core (scanqc.registration.kernels.rows);
    else
    numpy, ``block`` rows at a time (a Fortran-ordered array: the compiled pass is not warmed for it)."""
    from scanqc.registration.errors import ParameterError

    if not (
        isinstance(points, np.ndarray)
        and points.dtype == np.float64
        and points.ndim == 2
        and points.shape[1] == 3
        and points.flags.writeable
    ):
        raise ParameterError("apply_in_place takes a writable float64 (N, 3) array")
    R, t = np.ascontiguousarray(T[:3, :3], dtype=np.float64), np.ascontiguousarray(T[:3, 3], dtype=np.float64)
    if len(points) >= block and (points.flags.c_contiguous or not points.flags.f_contiguous):  # (the layouts warmed)
        from scanqc.registration.kernels.rows import move_rows

        move_rows(points, R, t)
        return points
    for s in range(0, len(points), block):
        rows = points[s : s + block]
        moved = rows @ R.T
        moved += t
        rows[...] = moved
    return points


def rotate(T: Transform, vectors: Points) -> Points:
    """Rotate direction vectors (normals) by the rotation part of ``T``."""
    return np.asarray(vectors, dtype=np.float64) @ T[:3, :3].T


def invert(T: Transform) -> Transform:
    """Exact inverse of a rigid transform."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def translation(t: ArrayLike) -> Transform:
    return make_transform(None, t)


def project_to_rotation(M: ArrayLike) -> NDArray[np.float64]:
    """Closest proper rotation to a 3x3 matrix (SVD)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def exp_se3(xi: ArrayLike) -> Transform:
    """SE(3) increment from a 6-vector ``[wx, wy, wz, tx, ty, tz]`` (rotation vector, translation)."""
    xi = np.asarray(xi, dtype=np.float64)
    w, v = xi[:3], xi[3:]
    theta = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if theta < 1e-12:
        R = np.eye(3) + K
    else:
        R = np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K @ K
    return make_transform(project_to_rotation(R), v)


def rotation_angle_deg(R: ArrayLike) -> float:
    """Angle of a rotation matrix, in degrees, in [0, 180]."""
    c = (np.trace(np.asarray(R)[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def pose_error(T_est: Transform, T_ref: Transform) -> tuple[float, float]:
    """(rotation error in degrees, translation error in file units) of ``inv(T_ref) @ T_est``."""
    D = invert(T_ref) @ T_est
    return rotation_angle_deg(D[:3, :3]), float(np.linalg.norm(D[:3, 3]))


def random_rotation(rng: np.random.Generator, *, max_angle_deg: float = 180.0) -> NDArray[np.float64]:
    """A rotation with a uniformly random axis and an angle uniform in [0, max_angle_deg]."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(rng.uniform(0.0, max_angle_deg))
    return exp_se3(np.concatenate([axis * angle, np.zeros(3)]))[:3, :3]


def quat_xyzw_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a unit quaternion written (qx, qy, qz, qw)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_stanford_conf(path: str) -> dict[str, Transform]:
    """Poses ``T_world_scan`` from a Stanford ``.conf`` file, keyed by scan file name.

    The files write the quaternion (qx, qy, qz, qw) and the scans align with qw negated:
    ``p_world = R(qx, qy, qz, -qw) p + t`` (verified on the bunny, see samples/README.md).
    """
    poses: dict[str, Transform] = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            parts = line.split()
            if len(parts) == 9 and parts[0] == "bmesh":
                t = [float(v) for v in parts[2:5]]
                qx, qy, qz, qw = (float(v) for v in parts[5:9])
                poses[parts[1]] = make_transform(quat_xyzw_to_matrix([qx, qy, qz, -qw]), t)
    return poses


def fit_rigid(source: Points, target: Points) -> Transform:
    """Least-squares rigid transform with ``target ~ apply(T, source)`` from three or more point
    pairs (Kabsch / Umeyama without scale); refuses pairs that are too few or collinear."""
    from scanqc.registration.errors import ParameterError

    S = np.asarray(source, dtype=np.float64)
    D = np.asarray(target, dtype=np.float64)
    if S.shape != D.shape or S.ndim != 2 or S.shape[1] != 3:
        raise ParameterError(f"point pairs must be two (N, 3) arrays of equal shape, got {S.shape} and {D.shape}")
    if len(S) < 3:
        raise ParameterError(f"need at least 3 point pairs, got {len(S)}")
    cs, cd = S.mean(0), D.mean(0)
    sv = np.linalg.svd(S - cs, compute_uv=False)
    if sv[1] < 1e-9 * max(sv[0], 1e-300):
        raise ParameterError("the picked points are (nearly) on one line: pick three or more spread-out pairs")
    H = (S - cs).T @ (D - cd)
    R = project_to_rotation(H.T)
    return make_transform(R, cd - R @ cs)
