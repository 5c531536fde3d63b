"""scanqc.registration.kernels.raster: the depth-tested point rasteriser of the report's deviation maps, checked
against the painter's algorithm it replaced (sort by depth, draw far to near, the last drawn wins)."""

import numpy as np
import pytest

from scanqc.registration.kernels.raster import splat_indices


def painter(px, py, depth, k, W, H):
    order = np.argsort(depth, kind="stable")  # far first; among equal depths, the later point last
    d = np.arange(k) - (k - 1) // 2
    cx = np.clip(px[order][:, None, None] + d[None, None, :], 0, W - 1)
    cy = np.clip(py[order][:, None, None] + d[None, :, None], 0, H - 1)
    lin = (cy * W + cx).reshape(-1)
    top = np.full(H * W, -1, np.int64)
    np.maximum.at(top, lin, np.arange(len(lin)))
    out = np.full(H * W, -1, np.int64)
    hit = top >= 0
    out[hit] = order[top[hit] // (k * k)]
    return out


@pytest.mark.parametrize("n,k,W,H", [(20_000, 1, 64, 48), (20_000, 4, 97, 31), (3_000, 8, 40, 40), (5, 3, 1, 1)])
def test_the_nearest_point_wins_each_pixel_as_the_painter_draws_it(n, k, W, H):
    rng = np.random.default_rng(n + k)
    px, py = rng.integers(-5, W + 5, n), rng.integers(-5, H + 5, n)  # some beyond the edges: clipped onto them
    depth = rng.integers(0, 50, n).astype(float)  # many ties: the later point wins, as drawn last
    got = splat_indices(px, py, depth, k, W, H)
    assert np.array_equal(got, painter(px, py, depth, k, W, H))
    assert (got >= 0).sum() > 0


def test_uncovered_pixels_stay_empty_and_bad_shapes_are_refused():
    got = splat_indices(np.array([0]), np.array([0]), np.array([1.0]), 2, 5, 5).reshape(5, 5)
    assert (got[:2, :2] == 0).all() and (got >= 0).sum() == 4
    with pytest.raises(ValueError):
        splat_indices(np.array([0, 1]), np.array([0]), np.array([1.0]), 1, 5, 5)
    with pytest.raises(ValueError):
        splat_indices(np.array([0]), np.array([0]), np.array([1.0]), 0, 5, 5)
