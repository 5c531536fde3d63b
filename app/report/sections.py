"""Section figures (the cut of the scan against the nominal outline, with deviation whiskers) and
section_N.csv."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scanqc.app.report.figures import deviation_colors, figure_png


def whisker_gain(cut, tol) -> float:
    """How much the whiskers are magnified: the band's width drawn as 5 % of the section's extent."""
    pts = np.concatenate([cut.points_uv, cut.nominal_uv.reshape(-1, 2)]) if len(cut.nominal_uv) else cut.points_uv
    extent = float(np.ptp(pts, axis=0).max()) if len(pts) else 1.0
    band = max(tol.upper - tol.lower, 1e-300)
    return max(1.0, 0.05 * extent / band)


def section_figure(cut, tol, *, unit: str = "", rng: float | None = None, max_whiskers: int = 400):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(8.0, 6.0), dpi=100)
    if len(cut.nominal_uv):
        ax.add_collection(  # the nominal outline on top, solid and clear of the points under it
            LineCollection(cut.nominal_uv, colors="black", linewidths=1.4, label="nominal", zorder=3)
        )
    if len(cut.deviations):
        k = whisker_gain(cut, tol)
        sel = np.linspace(0, len(cut.deviations) - 1, min(max_whiskers, len(cut.deviations))).astype(int)
        tips = cut.closest_uv[sel] + k * (cut.points_uv[sel] - cut.closest_uv[sel])
        colors = deviation_colors(cut.deviations, tol, rng)
        ax.add_collection(
            LineCollection(np.stack([cut.closest_uv[sel], tips], axis=1), colors=colors[sel], linewidths=1.2)
        )
        ax.scatter(cut.points_uv[:, 0], cut.points_uv[:, 1], c=colors, s=1.5, label="scan", zorder=2, linewidths=0)
        d = cut.deviations
        title = (
            f"section {cut.plane.name}: {len(d)} points, deviation {d.min():+.4g} .. {d.max():+.4g} {unit}, "
            f"whiskers x{k:.3g}"
        )
    else:
        title = f"section {cut.plane.name}: " + (
            "the plane misses the part" if not len(cut.nominal_uv) else "no scan points"
        )
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(f"u ({unit})" if unit else "u")
    ax.set_ylabel(f"v ({unit})" if unit else "v")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale()
    fig.tight_layout()
    return fig


def section_pngs(cuts, tol, *, unit: str, rng) -> list[bytes]:
    return [figure_png(section_figure(c, tol, unit=unit, rng=rng)) for c in cuts]


def write_section_csv(path: Path, cut, points_cad) -> None:
    """``u,v,x,y,z,deviation,closest_u,closest_v``: the section's scan points (CAD frame)."""
    P = points_cad[cut.index]
    data = np.column_stack([cut.points_uv, P, cut.deviations, cut.closest_uv])
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write(
            f"# section {cut.plane.name}: point {cut.plane.point.tolist()} normal {cut.plane.normal.tolist()} "
            f"u_axis {cut.u_axis.tolist()} v_axis {cut.v_axis.tolist()}\n"
        )
        fh.write("u,v,x,y,z,deviation,closest_u,closest_v\n")
        for row in data:
            fh.write(",".join(f"{v:.9g}" for v in row) + "\n")
