"""Registration cases on the real data in ../shared/data (or $SCANQC_DATA), with known answers.

Each case is a source/target pair in the same units, the true T_target_source, tolerances, and a
label. The source is moved by a seeded random rigid motion, so the answer is known exactly:
T_gt = T_true @ inv(T_motion).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scanqc.registration.io import load_points
from scanqc.registration.transforms import apply, invert, make_transform, random_rotation, read_stanford_conf

DATA = Path(os.environ.get("SCANQC_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


@dataclass(frozen=True, eq=False)
class Case:
    label: str
    family: str  # bunny | lidar | 3dmatch | negative
    source: np.ndarray
    target: np.ndarray
    T_gt: np.ndarray | None  # None for negative cases (must fail)
    rot_tol_deg: float
    trans_tol: float
    ref_voxel: float  # the well-chosen voxel handed to the Open3D reference


def _rigid(rng, pts, *, max_shift):
    T = make_transform(random_rotation(rng), rng.uniform(-max_shift, max_shift, 3))
    c = pts.mean(0)
    # rotate about the centroid so the motion is a pure re-orientation plus a bounded shift
    T = make_transform(None, c) @ T @ make_transform(None, -c)
    return T


def _variant(rng, pts, kind, *, noise, extent):
    if kind == "clean":
        return pts
    if kind == "noisy":  # Gaussian noise plus 5 % uniform outliers in the bounding box
        p = pts + rng.normal(scale=noise, size=pts.shape)
        lo, hi = pts.min(0), pts.max(0)
        out = rng.uniform(lo, hi, size=(int(0.05 * len(pts)), 3))
        return np.vstack([p, out])
    if kind == "sparse":  # 25 % density
        return pts[rng.random(len(pts)) < 0.25]
    raise ValueError(kind)


def bunny_cases(
    trials: int, seed: int = 0, sources=("bun045", "bun315", "bun090", "bun270"), variants=("clean", "noisy", "sparse")
):
    d = DATA / "stanford_bunny"
    poses = read_stanford_conf(str(d / "bun.conf"))
    tgt = load_points(d / "bun000.ply").points
    rng = np.random.default_rng(seed)
    out = []
    for name in sources:
        src = load_points(d / f"{name}.ply").points
        T_true = invert(poses["bun000.ply"]) @ poses[f"{name}.ply"]
        for kind in variants:
            for k in range(trials):
                s = _variant(rng, src, kind, noise=0.0003, extent=0.15)
                t = _variant(rng, tgt, kind, noise=0.0003, extent=0.15)
                M = _rigid(rng, s, max_shift=0.1)
                out.append(
                    Case(
                        f"bunny {name}->bun000 {kind} #{k}",
                        "bunny",
                        apply(M, s),
                        t,
                        T_true @ invert(M),
                        2.0,
                        0.002,
                        0.005,
                    )
                )
    return out


def _moved_pair(label, family, src, tgt, T_true, trials, seed, *, max_shift, rot_tol, trans_tol, ref_voxel):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(trials):
        M = _rigid(rng, src, max_shift=max_shift)
        out.append(Case(f"{label} #{k}", family, apply(M, src), tgt, T_true @ invert(M), rot_tol, trans_tol, ref_voxel))
    return out


def lidar_cases(trials: int, seed: int = 1):
    d = DATA / "registration_pairs" / "lidar_small_gicp"
    src, tgt = load_points(d / "source.ply").points, load_points(d / "target.ply").points
    T_true = np.loadtxt(d / "T_target_source.txt").reshape(4, 4)
    return _moved_pair(
        "lidar small_gicp",
        "lidar",
        src,
        tgt,
        T_true,
        trials,
        seed,
        max_shift=5.0,
        rot_tol=0.5,
        trans_tol=0.10,
        ref_voxel=1.0,
    )


def threedmatch_cases(trials: int, seed: int = 2):
    d = DATA / "registration_pairs" / "3dmatch_geotransformer"
    src, tgt, T_true = np.load(d / "src.npy"), np.load(d / "ref.npy"), np.load(d / "gt.npy")
    return _moved_pair(
        "3dmatch",
        "3dmatch",
        src,
        tgt,
        T_true,
        trials,
        seed,
        max_shift=1.0,
        rot_tol=15.0,
        trans_tol=0.30,
        ref_voxel=0.08,
    )


def negative_cases(trials: int, seed: int = 3):
    d = DATA / "stanford_bunny"
    tgt = load_points(d / "bun000.ply").points
    back = load_points(d / "bun180.ply").points
    rng = np.random.default_rng(seed)
    out = []
    for k in range(trials):
        M = _rigid(rng, back, max_shift=0.1)
        out.append(Case(f"negative bun180->bun000 #{k}", "negative", apply(M, back), tgt, None, 0, 0, 0.005))
        lo, hi = tgt.min(0), tgt.max(0)
        noise = rng.uniform(lo, hi, size=(20000, 3))
        out.append(Case(f"negative uniform-noise->bun000 #{k}", "negative", noise, tgt, None, 0, 0, 0.005))
    return out


def all_cases(trials: int = 3):
    return bunny_cases(trials) + lidar_cases(trials) + threedmatch_cases(trials) + negative_cases(max(1, trials // 2))
