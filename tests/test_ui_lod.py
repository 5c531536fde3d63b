"""The UI's level of detail (scanqc.app.ui.lod): which full-resolution points a view adds to a big scan's
subset, on a plate of a million points with known geometry."""

from __future__ import annotations

import numpy as np

from scanqc.app.ui.lod import DETAIL_POINTS, detail_indices, in_view


def _plate(n: int = 1_000_000) -> np.ndarray:
    rng = np.random.default_rng(3)
    return np.column_stack([rng.uniform(0, 200, n), rng.uniform(0, 100, n), rng.normal(0, 0.01, n)])


def test_a_close_view_adds_the_points_in_its_cone_and_only_those():
    P = _plate()
    eye, forward, tan_half = np.array([20.0, 20.0, 10.0]), np.array([0.0, 0.0, -1.0]), 0.5  # a 10 mm-radius spot
    idx = detail_indices(P, 200_000, eye, forward, tan_half)
    inside = np.hypot(P[:, 0] - 20, P[:, 1] - 20) <= 0.5 * (10.0 - P[:, 2])
    assert idx is not None and set(idx.tolist()) == set(np.flatnonzero(inside).tolist())  # ~15,700 points, all of them
    assert np.all(np.diff(idx) > 0)


def test_a_whole_view_a_small_scan_and_a_view_away_add_nothing():
    P = _plate()
    assert detail_indices(P, 200_000, [100, 50, 500], [0, 0, -1], 0.5) is None  # seen whole: the subset shows it
    assert detail_indices(P, 200_000, [100, 50, 10], [0, 0, 1], 0.5) is None  # looking away
    assert detail_indices(P[:150_000], 200_000, [20, 20, 10], [0, 0, -1], 0.5) is None  # all of it is drawn already
    assert not in_view(np.array([[0.0, 0, 0]]), np.array([0.0, 0, 1]), np.array([0.0, 0, 1]), 0.5).any()  # behind


def test_a_view_holding_more_than_the_budget_gets_a_seeded_subset_of_it():
    P = _plate()
    a = detail_indices(P, 200_000, [100, 50, 40], [0, 0, -1], 1.3)  # ~40 % of the plate in view
    b = detail_indices(P, 200_000, [100, 50, 40], [0, 0, -1], 1.3)
    assert len(a) == DETAIL_POINTS and np.array_equal(a, b)
    assert in_view(P[a], np.array([100.0, 50, 40]), np.array([0.0, 0, -1]), 1.3).all()


def test_a_scan_whose_box_is_in_view_is_seen_whole_without_a_pass_over_its_points(monkeypatch):
    """The camera framing a scan (after a load, an inspection) shows all of it: its bounding box's corners
    decide, no test of a million points while the inspection runs beside it."""
    import scanqc.app.ui.lod as L

    P, sizes, real = _plate(), [], L.in_view
    monkeypatch.setattr(L, "in_view", lambda Q, *a: (sizes.append(len(Q)), real(Q, *a))[1])
    assert L.detail_indices(P, 200_000, [100, 50, 500], [0, 0, -1], 0.5) is None and sizes == [8]
    sizes.clear()
    assert L.detail_indices(P, 200_000, [100, 50, 40], [0, 0, -1], 1.3) is not None and sizes == [8, len(P)]
