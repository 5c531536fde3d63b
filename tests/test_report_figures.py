"""The report's colour map, maps and histogram (scanqc.app.report.figures, scanqc.app.report.maps)."""

import io

import numpy as np
import pytest
from PIL import Image

from scanqc.app.report.figures import GREY, N_COLORS, color_range, colormap, deviation_colors, deviation_colors_u8
from scanqc.app.report.maps import histogram_png, nice_ticks, tick_text, views_png
from scanqc.registration.inspection.statistics import Tolerance


@pytest.mark.parametrize(
    "tol,rng",
    [
        (Tolerance.symmetric(0.1), None),
        (Tolerance(0.1, -0.05), None),
        (Tolerance(0.02, 0.0), None),
        (Tolerance.symmetric(0.1), 0.05),
        (Tolerance(0.3, -0.01), 1.0),
    ],
)
def test_the_colours_are_matplotlibs_colormap_without_importing_it(tol, rng):
    lo, hi = color_range(tol, rng)
    d = np.r_[np.linspace(lo - 0.1, hi + 0.1, 20_001), lo, hi, 0.0, tol.lower, tol.upper]
    cmap = colormap(tol, lo, hi)
    ref = cmap(np.clip((d - lo) / (hi - lo), 0, 1))[:, :3]
    ref[d < lo], ref[d > hi] = GREY[0], GREY[1]
    assert cmap.N == N_COLORS and np.array_equal(deviation_colors(d, tol, rng), ref)
    assert np.array_equal(deviation_colors_u8(d, tol, rng), np.round(ref * 255).astype(np.uint8))


def test_ticks_are_round_and_spelt_short():
    assert nice_ticks(-0.2, 0.2) == pytest.approx([-0.2, -0.1, 0.0, 0.1, 0.2])
    assert nice_ticks(-0.2, 0.2, 12) == pytest.approx([-0.2, -0.15, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15, 0.2])
    t = nice_ticks(0.0, 730_000.0)
    assert t[0] == 0 and all(b - a == t[1] - t[0] for a, b in zip(t, t[1:])) and 4 <= len(t) <= 9
    assert [tick_text(v, [-0.1, -0.05, 0.0]) for v in (-0.1, -0.05, 0.0)] == ["-0.10", "-0.05", "0"]


def _image(png):
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_the_maps_show_the_scan_in_its_colours_with_the_labels_and_bar():
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(0, 100, 60_000), rng.uniform(0, 50, 60_000), np.zeros(60_000)]  # a plate, seen from the top
    dev = np.where(np.linalg.norm(P[:, :2] - (20, 20), axis=1) < 5, 0.15, 0.0)  # one spot of excess material
    tol = Tolerance.symmetric(0.1)
    img = _image(views_png(P, dev, tol, labels=[("R1", (20.0, 20.0, 0.0))], unit="mm", only="top (+Z)"))
    assert img.shape == (902, 1100, 3)
    red, green = deviation_colors_u8(np.array([0.15, 0.0]), tol).astype(int)
    hit = lambda c: np.all(np.abs(img - c) <= 2, axis=2)  # noqa: E731
    assert hit(green).sum() > 50 * hit(red).sum() > 0  # mostly on nominal, the spot in its colour
    ys, xs = np.nonzero(hit(red))
    assert xs.mean() < 0.45 * 1100  # the spot at x = 20 of 100: in the left part of the plate
    bar = img[140:760, 990:1012]  # the colour bar, top (excess: red) to bottom (missing: blue)
    assert bar[5, 10, 0] > 150 > bar[-5, 10, 0] and bar[-5, 10, 2] > 100
    four = _image(views_png(P, dev, tol, unit="mm"))
    assert hit(green).sum() and np.all(np.abs(four - green) <= 2, axis=2).sum() > 1000


def test_the_histogram_has_its_bars_where_the_deviations_are():
    tol = Tolerance.symmetric(0.1)
    dev = np.random.default_rng(3).normal(0.05, 0.01, 100_000)
    img = _image(histogram_png(dev, tol, unit="mm"))
    assert img.shape == (396, 1100, 3)
    coloured = np.ptp(img, axis=2) > 40  # the bars (coloured), not the black and grey of axes and text
    # the x axis spans the colour range [-0.2, 0.2] (and the data's): deviations at 0.05 +/- 0.01 sit right of its
    # middle
    xs = np.nonzero(coloured[200:330].any(axis=0))[0]
    assert xs.min() > 0.5 * 1100 and xs.max() < 0.85 * 1100


def test_the_map_steps_at_the_band_limits_and_beyond_its_range_is_no_grey():
    """Just inside the band is green, just outside is yellow (excess) or light blue (missing): a step, as
    commercial maps draw it; past the colour range darker red or blue, never the grey of missing data."""
    tol = Tolerance.symmetric(0.1)
    inside_hi, outside_hi, inside_lo, outside_lo, nominal, far_hi, far_lo = deviation_colors(
        np.array([0.099, 0.101, -0.099, -0.101, 0.0, 0.5, -0.5]), tol
    )
    for c in (inside_hi, inside_lo, nominal):
        assert c[1] > c[0] and c[1] > c[2]  # green
    assert outside_hi[0] > 0.9 and outside_hi[2] < 0.3  # yellow
    assert outside_lo[2] > 0.9 and outside_lo[0] < 0.5  # light blue
    assert np.abs(outside_hi - inside_hi).sum() > 0.5 and np.abs(outside_lo - inside_lo).sum() > 0.5
    assert far_hi[0] > far_hi[1] + 0.2 and far_lo[2] > far_lo[0] + 0.2  # red and blue, darker than the ends
    assert np.ptp(far_hi) > 0.2 and np.ptp(far_lo) > 0.2  # not a grey
    edge_lo, edge_hi = deviation_colors(np.array([-0.099, 0.099]), tol)
    assert np.abs(edge_lo - edge_hi).sum() < 0.05 and np.abs(edge_lo - nominal).sum() > 0.3  # pale at both edges
