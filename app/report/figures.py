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
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    P = np.asarray(points)
    d = np.asarray(dev)
    pick = np.random.default_rng(seed).choice(len(P), size=min(max_points, len(P)), replace=False)
    P, d = P[pick], d[pick]
    rgb = deviation_colors(d, tol, rng)
    lo, hi = color_range(tol, rng)
    fig, axes = plt.subplots(2, 2, figsize=(10, 8.2))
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
    sm = ScalarMappable(norm=Normalize(lo, hi), cmap=colormap(tol, lo, hi))
    cb = fig.colorbar(sm, ax=axes.ravel().tolist(), fraction=0.03, pad=0.02, extend="both")
    cb.cmap.set_over(GREY)
    cb.cmap.set_under(GREY)
    for t in (tol.lower, tol.upper):
        if lo <= t <= hi:
            cb.ax.axhline(t, color="black", linewidth=2)
    cb.set_label(f"deviation (band [{tol.lower:g}, {tol.upper:g}] marked; grey beyond [{lo:g}, {hi:g}])")
    return fig


def histogram_figure(dev, tol, *, rng: float | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.asarray(dev)
    lo, hi = color_range(tol, rng)
    span = max(hi, float(np.percentile(d, 99.5))) - min(lo, float(np.percentile(d, 0.5)))
    a, b = min(lo, float(np.percentile(d, 0.5))) - 0.02 * span, max(hi, float(np.percentile(d, 99.5))) + 0.02 * span
    fig, ax = plt.subplots(figsize=(10, 3.6))
    counts, edges = np.histogram(np.clip(d, a, b), bins=120, range=(a, b))
    centers = (edges[:-1] + edges[1:]) / 2
    ax.bar(centers, counts, width=edges[1] - edges[0], color=deviation_colors(centers, tol, rng), edgecolor="none")
    for t, name in ((tol.lower, "lower"), (tol.upper, "upper")):
        ax.axvline(t, color="black", linestyle="--", linewidth=1.2)
        ax.text(t, ax.get_ylim()[1] * 0.95, f" {name} {t:g}", fontsize=8, va="top")
    ax.axvline(float(np.mean(d)), color="#444", linewidth=1)
    ax.set_xlabel("deviation (CAD units; positive = excess material)")
    ax.set_ylabel("points")
    ax.set_xlim(a, b)
    return fig


def figure_png(fig) -> bytes:
    import matplotlib.pyplot as plt

    try:
        return _png(fig)
    finally:
        plt.close(fig)
