"""Shared fixtures: the real samples loaded once, their ground truth, seeded rng, named tolerances."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import load_points
from scanqc.registration.transforms import invert, pose_error, read_stanford_conf

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
BUNNY = SAMPLES / "bunny"

# Named tolerances (file units of the bunny: metres)
BUNNY_ROT_DEG = 2.0
BUNNY_TRANS = 0.002


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def bunny_poses() -> dict:
    return read_stanford_conf(str(BUNNY / "bun.conf"))


@pytest.fixture(scope="session")
def bunny():
    """Loaded bunny scans by name (bun000, bun045, ...), each a PointCloud in its scan frame."""
    cache: dict = {}

    def get(name: str):
        if name not in cache:
            cache[name] = load_points(BUNNY / f"{name}.ply")
        return cache[name]

    return get


@pytest.fixture(scope="session")
def bunny_gt(bunny_poses):
    """True T_target_source between two bunny scans, from bun.conf."""

    def gt(source: str, target: str) -> np.ndarray:
        return invert(bunny_poses[f"{target}.ply"]) @ bunny_poses[f"{source}.ply"]

    return gt


def assert_pose_close(T_est, T_gt, *, rot_tol_deg: float, trans_tol: float) -> None:
    rot, trans = pose_error(T_est, T_gt)
    assert rot < rot_tol_deg and trans < trans_tol, (
        f"pose error {rot:.3f} deg, {trans:.6g} (tol {rot_tol_deg} deg, {trans_tol})"
    )


def asymmetric_shape(rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """Points on three unequal perpendicular planes plus a tilted patch: no symmetry, well-conditioned."""
    k = n // 4
    a = np.c_[rng.uniform(0, 1.0, k), rng.uniform(0, 0.6, k), np.zeros(k)]
    b = np.c_[np.zeros(k), rng.uniform(0, 0.6, k), rng.uniform(0, 0.8, k)]
    c = np.c_[rng.uniform(0, 1.0, k), np.zeros(k), rng.uniform(0, 0.4, k)]
    u, v = rng.uniform(0, 0.3, k), rng.uniform(0, 0.3, k)
    d = np.c_[0.5 + u, 0.3 + v, 0.2 + 0.5 * u + 0.2 * v]
    return np.vstack([a, b, c, d])
