"""Report figures: the colour map, the views' points rasterised, the histogram's bins (drawn by
:mod:`.maps`); the sections' figures and the UI's colour bar rendered with matplotlib (Agg).

One colour map serves the figures, the PLY and the UI: blue (missing material) through green
(on nominal) to red (excess), stepping at the band's limits; beyond the colour range darker blue or red.
"""

from __future__ import annotations

import io

import numpy as np

# beyond the colour range: darker than its ends, one colour a side (never grey: that reads as no data)
BEYOND = np.array([[0.02, 0.03, 0.28], [0.4, 0.0, 0.08]])  # below, above
GREY = BEYOND  # (the old name: the colours beyond the range)


def color_range(tol, rng: float | None = None) -> tuple[float, float]:
    """The colour range: +/- ``rng``, by default twice the tolerance band; never narrower than the band
    itself (then 1.25x it), so the band's limits are always on the scale and marked."""
    band = max(abs(tol.upper), abs(tol.lower))
    half = 2.0 * band if rng is None else max(abs(rng), 1.25 * band if abs(rng) < band else 0.0)
    return -half, half


N_COLORS = 512  # entries of the colour map's table

DEEP_BLUE, LIGHT_BLUE = np.array([0.05, 0.1, 0.55]), np.array([0.35, 0.7, 1.0])
GREEN, PALE_GREEN = np.array([0.1, 0.62, 0.22]), np.array([0.62, 0.88, 0.52])
YELLOW, RED = np.array([1.0, 0.82, 0.1]), np.array([0.75, 0.05, 0.05])


def color_stops(tol, lo: float, hi: float) -> list[tuple[float, tuple[float, float, float]]]:
    """The colour map's anchors (position in [0, 1], RGB), in order: deep blue at lo, light blue at the
    band's lower limit, then a step into the band (pale green at its edges, green at nominal), a step out of
    it into yellow at its upper limit, red at hi. Inside the band is green only; just outside is not."""

    def pos(v):
        return float(np.clip((v - lo) / (hi - lo), 0.0, 1.0))

    ref = float(np.clip(0.0, tol.lower, tol.upper))
    return [
        (0.0, tuple(DEEP_BLUE)),
        (pos(tol.lower), tuple(LIGHT_BLUE)),
        (pos(tol.lower), tuple(PALE_GREEN)),
        (pos(ref), tuple(GREEN)),
        (pos(tol.upper), tuple(PALE_GREEN)),
        (pos(tol.upper), tuple(YELLOW)),
        (1.0, tuple(RED)),
    ]


def _table(tol, lo: float, hi: float) -> np.ndarray:
    """(N_COLORS, 3) RGB in [0, 1]: the colour of each row's centre value, stepping at the band's limits
    (commercial maps do: a point just out of tolerance must not look like one just in)."""
    v = lo + (np.arange(N_COLORS) + 0.5) / N_COLORS * (hi - lo)

    def ramp(a, b, ca, cb, x):
        span = b - a if abs(b - a) > 1e-300 else 1e-300  # (b may lie below a: the ramp runs down)
        t = np.clip((x - a) / span, 0.0, 1.0)[:, None]
        return ca + t * (cb - ca)

    ref = float(np.clip(0.0, tol.lower, tol.upper))
    out = np.where(
        (v < tol.lower)[:, None],
        ramp(lo, tol.lower, DEEP_BLUE, LIGHT_BLUE, v),
        np.where(
            (v > tol.upper)[:, None],
            ramp(tol.upper, hi, YELLOW, RED, v),
            np.where(
                (v < ref)[:, None],
                ramp(ref, tol.lower, GREEN, PALE_GREEN, v),
                ramp(ref, tol.upper, GREEN, PALE_GREEN, v),
            ),
        ),
    )
    return np.clip(out, 0.0, 1.0)


def colormap(tol, lo: float, hi: float):
    """The colour map as a matplotlib colormap (the sections' figures and the UI's colour bar): its own table."""
    from matplotlib.colors import ListedColormap

    return ListedColormap(_table(tol, lo, hi), name="scanqc")


def _rows(d: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The table row of each deviation (the colour map's indexing of clip((d - lo) / (hi - lo), 0, 1))."""
    return np.clip((np.clip((d - lo) / (hi - lo), 0, 1) * N_COLORS).astype(np.int64), 0, N_COLORS - 1)


def deviation_colors(dev, tol, rng: float | None = None) -> np.ndarray:
    """(N, 3) RGB in [0, 1] for deviations; darker blue or red beyond the colour range."""
    lo, hi = color_range(tol, rng)
    d = np.asarray(dev, dtype=np.float64)
    rgb = _table(tol, lo, hi)[_rows(d, lo, hi)]
    rgb[d < lo], rgb[d > hi] = BEYOND[0], BEYOND[1]
    return rgb


def color_table(tol, rng: float | None = None):
    """(lo, hi, table, beyond): the colour range, the colour map's table as (N, 3) uint8 (a deviation d
    takes row clip(clip((d - lo) / (hi - lo), 0, 1) * N, 0, N - 1)) and the (2, 3) uint8 colours below and
    above the range."""
    lo, hi = color_range(tol, rng)
    lut = np.round(_table(tol, lo, hi) * 255).astype(np.uint8)
    return lo, hi, lut, np.round(BEYOND * 255).astype(np.uint8)


def deviation_colors_u8(dev, tol, rng: float | None = None) -> np.ndarray:
    """:func:`deviation_colors` as (N, 3) uint8, through the colour map's own table (the same colours,
    without an (N, 4) float array: ten million points cost ~0.2 s, not ~2 s)."""
    lo, hi, lut, beyond = color_table(tol, rng)
    d = np.asarray(dev, dtype=np.float64)
    rgb = lut[_rows(d, lo, hi)]
    rgb[d < lo], rgb[d > hi] = beyond[0], beyond[1]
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


def draw_colorbar(
    ax, tol, rng: float | None = None, *, orientation: str = "horizontal", unit: str = "", what: str = "deviation"
) -> None:
    """The colour bar of the deviation map, drawn into ``ax``: the colour map over the colour range,
    the tolerance band's limits as black lines, what lies beyond the range named. The report's map and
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
    band = "band " if what == "deviation" else ""
    label = (
        f"{what}{' (' + unit + ')' if unit else ''}: {band}[{tol.lower:g}, {tol.upper:g}]{u} green; darker "
        f"beyond [{lo:g}, {hi:g}]"
    )
    (ax.set_ylabel if vertical else ax.set_xlabel)(label, fontsize=7 if not vertical else 9)


def colorbar_image(tol, rng: float | None = None, *, unit: str = "", what: str = "deviation") -> np.ndarray:
    """The colour bar alone as an RGB uint8 image (the UI shows it beside the heatmap); ``what``: the
    quantity and its band (the deviation and the tolerance band by default)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    fig, ax = plt.subplots(figsize=(4.0, 0.9), dpi=100)
    draw_colorbar(ax, tol, rng, unit=unit, what=what)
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
