"""Report figures, rendered with matplotlib's Agg backend (no display, no GPU).

One colour map serves the figures, the PLY and the UI: blue (missing material) through green
(on nominal) to red (excess); points beyond the colour range are grey.
"""

from __future__ import annotations

import io

import numpy as np

GREY = np.array([0.62, 0.62, 0.62])


def color_range(tol, rng: float | None = None) -> tuple[float, float]:
    """Default colour range: twice the tolerance band on each side of zero."""
    if rng is not None:
        return -abs(rng), abs(rng)
    half = 2.0 * max(abs(tol.upper), abs(tol.lower))
    return -half, half


def colormap(tol, lo: float, hi: float):
    """A piecewise-linear map with the tolerance band in green: stops at lo, lower, 0, upper, hi."""
    from matplotlib.colors import LinearSegmentedColormap

    def pos(v):
        return float(np.clip((v - lo) / (hi - lo), 0.0, 1.0))

    stops = sorted({0.0: (0.05, 0.1, 0.55), pos(min(tol.lower, 0)): (0.1, 0.75, 0.95), pos(0.0): (0.15, 0.7, 0.25),
                    pos(max(tol.upper, 0)): (0.98, 0.85, 0.1), 1.0: (0.75, 0.05, 0.05)}.items())
    return LinearSegmentedColormap.from_list("scanqc", stops, N=512)


def deviation_colors(dev, tol, rng: float | None = None) -> np.ndarray:
    """(N, 3) RGB in [0, 1] for deviations; grey beyond the colour range."""
    lo, hi = color_range(tol, rng)
    cmap = colormap(tol, lo, hi)
    d = np.asarray(dev, dtype=np.float64)
    rgb = cmap(np.clip((d - lo) / (hi - lo), 0, 1))[:, :3]
    rgb[(d < lo) | (d > hi)] = GREY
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


def views_figure(points, dev, tol, *, cad_points=None, rng: float | None = None, max_points: int = 60000, seed: int = 0):
    """Four fixed orthographic views of the scan coloured by deviation (painter's algorithm: far
    points drawn first), the CAD in light grey behind, and a colour bar marking the tolerance band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    P = np.asarray(points)
    d = np.asarray(dev)
    pick = np.random.default_rng(seed).choice(len(P), size=min(max_points, len(P)), replace=False)
    P, d = P[pick], d[pick]
    rgb = deviation_colors(d, tol, rng)
    fig, axes = plt.subplots(2, 2, figsize=(10, 8.2))
    fig.subplots_adjust(right=0.88)
    for ax, (title, view, up) in zip(axes.ravel(), VIEWS):
        v = np.asarray(view, float)
        v /= np.linalg.norm(v)
        u = np.asarray(up, float)
        x_axis = np.cross(u, v)
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(v, x_axis)
        if cad_points is not None:
            C = np.asarray(cad_points)
            order = np.argsort(C @ v)
            ax.scatter(C[order] @ x_axis, C[order] @ y_axis, s=0.6, c=[[0.88, 0.88, 0.88]], linewidths=0, rasterized=True)
        order = np.argsort(P @ v)
        ax.scatter(P[order] @ x_axis, P[order] @ y_axis, s=1.2, c=rgb[order], linewidths=0, rasterized=True)
        ax.set_title(title, fontsize=10)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_visible(False)
    cax = fig.add_axes([0.9, 0.15, 0.02, 0.7])
    draw_colorbar(cax, tol, rng, orientation="vertical")
    return fig


def draw_colorbar(ax, tol, rng: float | None = None, *, orientation: str = "horizontal") -> None:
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
    label = f"deviation (band [{tol.lower:g}, {tol.upper:g}] marked; grey beyond [{lo:g}, {hi:g}])"
    (ax.set_ylabel if vertical else ax.set_xlabel)(label, fontsize=7 if not vertical else 9)


def colorbar_image(tol, rng: float | None = None) -> np.ndarray:
    """The colour bar alone as an RGB uint8 image (the UI shows it beside the heatmap)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    fig, ax = plt.subplots(figsize=(4.0, 0.9), dpi=100)
    draw_colorbar(ax, tol, rng)
    fig.tight_layout(pad=0.2)
    return np.asarray(Image.open(io.BytesIO(figure_png(fig))).convert("RGB"))


def histogram_bins(dev, tol, rng: float | None = None, *, bins: int = 120):
    """Bins of the deviation histogram: (centres, counts, RGB colours in [0, 1], width). The range
    covers the colour range and the data's 0.5-99.5 % span; values beyond are clipped into the end
    bins. The report's histogram and the UI's draw these same bins."""
    d = np.asarray(dev, dtype=np.float64)
    lo, hi = color_range(tol, rng)
    q0, q1 = (float(v) for v in np.percentile(d, [0.5, 99.5])) if d.size else (lo, hi)
    span = max(hi, q1) - min(lo, q0)
    a, b = min(lo, q0) - 0.02 * span, max(hi, q1) + 0.02 * span
    counts, edges = np.histogram(np.clip(d, a, b), bins=bins, range=(a, b))
    centers = (edges[:-1] + edges[1:]) / 2
    return centers, counts, deviation_colors(centers, tol, rng), float(edges[1] - edges[0])


def histogram_figure(dev, tol, *, rng: float | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.asarray(dev)
    centers, counts, colors, width = histogram_bins(d, tol, rng)
    fig, ax = plt.subplots(figsize=(10, 3.6))
    ax.bar(centers, counts, width=width, color=colors, edgecolor="none")
    for t, name in ((tol.lower, "lower"), (tol.upper, "upper")):
        ax.axvline(t, color="black", linestyle="--", linewidth=1.2)
        ax.text(t, ax.get_ylim()[1] * 0.95, f" {name} {t:g}", fontsize=8, va="top")
    ax.axvline(float(np.mean(d)), color="#444", linewidth=1)
    ax.set_xlabel("deviation (CAD units; positive = excess material)")
    ax.set_ylabel("points")
    ax.set_xlim(centers[0] - width / 2, centers[-1] + width / 2)
    return fig


def figure_png(fig) -> bytes:
    import matplotlib.pyplot as plt

    try:
        return _png(fig)
    finally:
        plt.close(fig)
