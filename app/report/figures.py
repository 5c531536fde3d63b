"""Report figures: the colour map, the views' points rasterised, the histogram's bins (drawn by
:mod:`.maps`); the sections' figures and the UI's colour bar rendered with matplotlib (Agg).

One colour map serves the figures, the PLY and the UI: blue (missing material) through green
(on nominal) to red (excess); points beyond the colour range are grey.
"""

from __future__ import annotations

import io

import numpy as np

GREY = np.array([0.62, 0.62, 0.62])


def color_range(tol, rng: float | None = None) -> tuple[float, float]:
    """The colour range: +/- ``rng``, by default twice the tolerance band; never narrower than the band
    itself (then 1.25x it), so the band's limits are always on the scale and marked."""
    band = max(abs(tol.upper), abs(tol.lower))
    half = 2.0 * band if rng is None else max(abs(rng), 1.25 * band if abs(rng) < band else 0.0)
    return -half, half


N_COLORS = 512  # entries of the colour map's table


def color_stops(tol, lo: float, hi: float) -> list[tuple[float, tuple[float, float, float]]]:
    """The colour map's stops (position in [0, 1], RGB): at lo, the band's lower limit, 0, its upper
    limit and hi, linear between them; the band green."""

    def pos(v):
        return float(np.clip((v - lo) / (hi - lo), 0.0, 1.0))

    return sorted(
        {
            0.0: (0.05, 0.1, 0.55),
            pos(min(tol.lower, 0)): (0.1, 0.75, 0.95),
            pos(0.0): (0.15, 0.7, 0.25),
            pos(max(tol.upper, 0)): (0.98, 0.85, 0.1),
            1.0: (0.75, 0.05, 0.05),
        }.items()
    )


def colormap(tol, lo: float, hi: float):
    """The colour map as a matplotlib colormap (the sections' figures and the UI's colour bar)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("scanqc", color_stops(tol, lo, hi), N=N_COLORS)


def _table(tol, lo: float, hi: float) -> np.ndarray:
    """(N_COLORS, 3) RGB in [0, 1]: the entries matplotlib's LinearSegmentedColormap.from_list gives
    for :func:`color_stops`, computed as it computes them (its interpolation, term for term; tested
    against it), without importing matplotlib for a report."""
    stops = color_stops(tol, lo, hi)
    n = N_COLORS
    x = np.array([p for p, _ in stops]) * (n - 1)
    xind = (n - 1) * np.linspace(0, 1, n) ** 1.0
    ind = np.searchsorted(x, xind)[1:-1]
    distance = (xind[1:-1] - x[ind - 1]) / (x[ind] - x[ind - 1])
    out = np.empty((n, 3))
    for c in range(3):
        y = np.array([rgb[c] for _, rgb in stops])
        out[:, c] = np.clip(np.concatenate([[y[0]], distance * (y[ind] - y[ind - 1]) + y[ind - 1], [y[-1]]]), 0.0, 1.0)
    return out


def _rows(d: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The table row of each deviation (the colour map's indexing of clip((d - lo) / (hi - lo), 0, 1))."""
    return np.clip((np.clip((d - lo) / (hi - lo), 0, 1) * N_COLORS).astype(np.int64), 0, N_COLORS - 1)


def deviation_colors(dev, tol, rng: float | None = None) -> np.ndarray:
    """(N, 3) RGB in [0, 1] for deviations; grey beyond the colour range."""
    lo, hi = color_range(tol, rng)
    d = np.asarray(dev, dtype=np.float64)
    rgb = _table(tol, lo, hi)[_rows(d, lo, hi)]
    rgb[(d < lo) | (d > hi)] = GREY
    return rgb


def color_table(tol, rng: float | None = None):
    """(lo, hi, table, grey): the colour range, the colour map's table as (N, 3) uint8 (a deviation d
    takes row clip(clip((d - lo) / (hi - lo), 0, 1) * N, 0, N - 1)) and the uint8 grey beyond the range."""
    lo, hi = color_range(tol, rng)
    lut = np.round(_table(tol, lo, hi) * 255).astype(np.uint8)
    return lo, hi, lut, np.round(np.asarray(GREY) * 255).astype(np.uint8)


def deviation_colors_u8(dev, tol, rng: float | None = None) -> np.ndarray:
    """:func:`deviation_colors` as (N, 3) uint8, through the colour map's own table (the same colours,
    without an (N, 4) float array: ten million points cost ~0.2 s, not ~2 s)."""
    lo, hi, lut, grey = color_table(tol, rng)
    d = np.asarray(dev, dtype=np.float64)
    rgb = lut[_rows(d, lo, hi)]
    rgb[(d < lo) | (d > hi)] = grey
    return rgb


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


VIEWS = (  # (title, view direction from the part towards the viewer, up vector)
    ("isometric", (1.0, -1.0, 0.8), (0.0, 0.0, 1.0)),
    ("front (-Y)", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    ("top (+Z)", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    ("right (+X)", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
)


def view_points(
    points,
    dev,
    tol,
    *,
    rng: float | None = None,
    max_points: int = 200_000,
    seed: int = 0,
    spacing: float | None = None,
):
    """What the report's views draw: (subset of the points, their colours, how wide a point is drawn).
    At most ``max_points`` of the scan (seeded, in scan order), drawn about 2.5 x the subset's gaps wide
    so that a surface is drawn closed and hides what is behind it; ``spacing``: the whole scan's point
    spacing when known (the subset's is then that times sqrt(N / n), as on a surface), else measured."""
    P = np.asarray(points)
    d = np.asarray(dev)
    n_all = len(P)
    pick = _subset(n_all, max_points, seed)
    P, d = P[pick], d[pick]
    if spacing is not None and spacing > 0 and len(P):
        gaps = spacing * np.sqrt(n_all / len(P))
    else:
        from scanqc.registration.cloud.preprocess import measure_spacing

        gaps = measure_spacing(P) if len(P) > 1 else 0.0
    return P, deviation_colors(d, tol, rng), 2.5 * gaps


def _subset(n: int, k: int, seed: int) -> np.ndarray:
    """At most ``k`` of ``n`` indices, seeded, distinct, in scan order
    (scanqc.registration.cloud.preprocess.random_subset)."""
    from scanqc.registration.cloud.preprocess import random_subset

    return random_subset(n, k, seed)


def splat(layers, size: tuple[int, int]):
    """Points drawn into an RGB image, as a painter would: each layer ``(u, v, depth, rgb, size)`` over the
    one before, and within a layer the point nearest the viewer (largest depth) wins each pixel; a point
    covers a square of ``size`` (data units: the points' spacing, so a surface is drawn closed and hides
    what is behind it), 1 to 8 pixels wide. One compiled depth-tested pass a layer
    (:mod:`scanqc.registration.kernels.raster`; matplotlib's scatter drew ~60,000 markers in ~0.3 s a view). Returns
    the image (white where nothing is) and its extent for ``imshow``."""
    us = np.concatenate([L[0] for L in layers])
    vs = np.concatenate([L[1] for L in layers])
    lo, hi = np.array([us.min(), vs.min()]), np.array([us.max(), vs.max()])
    span = np.maximum(hi - lo, 1e-12)
    lo, hi = lo - 0.02 * span, hi + 0.02 * span
    scale = min(size[0] / (hi[0] - lo[0]), size[1] / (hi[1] - lo[1]))  # pixels per unit, the same both ways
    W, H = max(int(np.ceil((hi[0] - lo[0]) * scale)), 1), max(int(np.ceil((hi[1] - lo[1]) * scale)), 1)
    img = np.ones((H * W, 3))
    from scanqc.registration.kernels.raster import splat_indices

    for u, v, depth, rgb, size_ in layers:
        k = int(np.clip(np.ceil(size_ * scale), 1, 8))
        px = ((u - lo[0]) * scale).astype(np.int64)
        py = ((hi[1] - v) * scale).astype(np.int64)
        top = splat_indices(px, py, depth, k, W, H)  # per pixel, the nearest point covering it
        hit = np.flatnonzero(top >= 0)
        img[hit] = rgb[top[hit]]
    return img.reshape(H, W, 3), (lo[0], lo[0] + W / scale, hi[1] - H / scale, hi[1])


def draw_colorbar(ax, tol, rng: float | None = None, *, orientation: str = "horizontal", unit: str = "") -> None:
    """The colour bar of the deviation map, drawn into ``ax``: the colour map over the colour range,
    the tolerance band's limits as black lines, grey (beyond the range) named. The report's map and
    the UI's colour bar both use it."""
    lo, hi = color_range(tol, rng)
    grad = np.linspace(lo, hi, 512)
    vertical = orientation == "vertical"
    img = grad[:, None] if vertical else grad[None, :]
    extent = (0, 1, lo, hi) if vertical else (lo, hi, 0, 1)
    ax.imshow(img, aspect="auto", cmap=colormap(tol, lo, hi), extent=extent, vmin=lo, vmax=hi, origin="lower")
    line = ax.axhline if vertical else ax.axvline
    for v in (tol.lower, tol.upper):
        if lo < v < hi:
            line(v, color="k", lw=1.5)
    (ax.set_xticks if vertical else ax.set_yticks)([])
    if vertical:
        ax.yaxis.tick_right()
        ax.yaxis.set_label_position("right")
    ax.tick_params(labelsize=7)
    u = f" {unit}" if unit else ""
    label = (
        f"deviation{' (' + unit + ')' if unit else ''}: band [{tol.lower:g}, {tol.upper:g}]{u} marked; grey "
        f"beyond [{lo:g}, {hi:g}]"
    )
    (ax.set_ylabel if vertical else ax.set_xlabel)(label, fontsize=7 if not vertical else 9)


def colorbar_image(tol, rng: float | None = None, *, unit: str = "") -> np.ndarray:
    """The colour bar alone as an RGB uint8 image (the UI shows it beside the heatmap)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    fig, ax = plt.subplots(figsize=(4.0, 0.9), dpi=100)
    draw_colorbar(ax, tol, rng, unit=unit)
    fig.tight_layout(pad=0.2)
    return np.asarray(Image.open(io.BytesIO(figure_png(fig))).convert("RGB"))


def histogram_bins(dev, tol, rng: float | None = None, *, bins: int = 120, extremes=None):
    """Bins of the deviation histogram: (centres, counts, RGB colours in [0, 1], width). The range
    covers the colour range and the data's 0.5-99.5 % span; values beyond are clipped into the end
    bins. The report's histogram and the UI's draw these same bins. ``extremes``: the deviations'
    (min, max) when known (the inspection's statistics), saving a pass."""
    d = np.asarray(dev, dtype=np.float64)
    lo, hi = color_range(tol, rng)
    from scanqc.registration.kernels.order import histogram_clipped, percentiles  # compiled passes, no sorted copy

    ext = {} if extremes is None else {"lo": float(extremes[0]), "hi": float(extremes[1])}
    q0, q1 = (float(v) for v in percentiles(d, [0.5, 99.5], **ext)) if d.size else (lo, hi)
    span = max(hi, q1) - min(lo, q0)
    a, b = min(lo, q0) - 0.02 * span, max(hi, q1) + 0.02 * span
    counts, edges = histogram_clipped(d, a, b, bins)  # np.histogram's bins, the values beyond in the end bins
    centers = (edges[:-1] + edges[1:]) / 2
    return centers, counts, deviation_colors(centers, tol, rng), float(edges[1] - edges[0])


def figure_png(fig) -> bytes:
    """The figure as PNG bytes (110 dpi, cropped to what is drawn), closed."""
    import matplotlib.pyplot as plt

    try:
        return _png(fig)
    finally:
        plt.close(fig)
