"""The library functions the UI calls for picking, pair alignment and instant re-judging."""

from __future__ import annotations

import numpy as np
import pytest

from scanqc.registration import ParameterError
from scanqc.registration.geometry import pick_point
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.transforms import apply, exp_se3, fit_rigid, pose_error


def test_fit_rigid_recovers_a_motion_from_three_pairs(rng):
    T = exp_se3([0.3, -0.2, 0.5, 1.0, -2.0, 0.5])
    A = rng.uniform(-1, 1, (3, 3))
    rot, tr = pose_error(fit_rigid(A, apply(T, A)), T)
    assert rot < 1e-9 and tr < 1e-9
    noisy = apply(T, A) + rng.normal(scale=1e-3, size=A.shape)
    rot, tr = pose_error(fit_rigid(A, noisy), T)
    assert rot < 0.5 and tr < 0.01


@pytest.mark.parametrize(
    "src,dst",
    [
        (np.zeros((2, 3)), np.zeros((2, 3))),  # too few
        (np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)], np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)]),  # collinear
        (np.zeros((3, 3)), np.zeros((4, 3))),  # shapes differ
    ],
)
def test_fit_rigid_refuses_degenerate_pairs(src, dst):
    with pytest.raises(ParameterError):
        fit_rigid(src, dst)


def test_pick_point_takes_the_front_surface_under_the_ray(rng):
    front = np.c_[rng.uniform(-1, 1, (5000, 2)), np.zeros(5000)]
    back = front + [0, 0, -1.0]
    P = np.vstack([back, front])
    k = pick_point(P, [0.1, 0.2, 5.0], [0, 0, -1.0], radius=0.05)
    assert k is not None and k >= len(back) and np.hypot(P[k, 0] - 0.1, P[k, 1] - 0.2) < 0.05
    assert pick_point(P, [5.0, 5.0, 5.0], [0, 0, -1.0], radius=0.05) is None  # misses
    assert pick_point(P, [0.1, 0.2, 5.0], [0, 0, 1.0], radius=0.05) is None  # pointing away
    assert pick_point(P, [0, 0, 5.0], [0, 0, 0], radius=0.05) is None


def test_rejudge_changes_the_verdict_not_the_deviations(bunny):
    from scanqc.registration import InspectConfig, inspect, load_mesh, rejudge

    from .conftest import BUNNY

    cad = load_mesh(BUNNY / "reconstruction" / "bun_zipper_res2.ply")
    r = inspect(bunny("bun045"), cad, config=InspectConfig(Tolerance.symmetric(0.0001)))
    assert r.ok and r.verdict == "fail"
    wide = rejudge(r, Tolerance.symmetric(0.01), pass_pct=95.0)
    assert wide.verdict == "pass" and wide.stats.within_tolerance_pct > r.stats.within_tolerance_pct
    assert wide.deviations is r.deviations and np.array_equal(wide.T_cad_scan, r.T_cad_scan)
    assert "[-0.01, 0.01]" in wide.reason and wide.config.pass_pct == 95.0 and len(wide.regions) <= len(r.regions)
    with pytest.raises(ParameterError):
        rejudge(r, 0.01)


def test_the_ui_warm_up_runs_the_global_alignment():
    """The tab's warm-up inspection must take the path a real scan takes (global alignment, then the fit), not
    the shortcut of a scan already on the CAD, or the first real inspection pays Open3D's first calls."""
    from scanqc.app.ui.app import _warm_inspection

    r = _warm_inspection()
    assert r.ok and r.alignment is not None and not r.symmetry.has("as_given"), r.reason
