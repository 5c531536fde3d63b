"""What the tab shows in 3-D and in its charts: an item's node and geometry (float32 around the
workspace origin, moved by its node transform so a new pose never resends points), heatmap
colours, and the histogram figure from the report's own bins."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def wxyz(R: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(R).wxyz


def matrix(q, position) -> np.ndarray:
    import viser.transforms as vtf

    T = np.eye(4)
    T[:3, :3] = vtf.SO3(np.asarray(q, dtype=np.float64)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T


@dataclass(eq=False)
class ItemView:
    """The viser handles of one item: its frame node, its geometry, its panel folder and controls."""

    node: object = None
    geom: object = None
    gui: list = field(default_factory=list)


def draw(scene, item, D: np.ndarray) -> ItemView:
    """A frame node at display pose ``D`` with the item's geometry under it."""
    view = ItemView(node=scene.add_frame(f"/items/{item.id}", show_axes=False, wxyz=wxyz(D[:3, :3]), position=D[:3, 3]))
    draw_geom(scene, item, view)
    return view


def draw_geom(scene, item, view: ItemView) -> None:
    if item.mesh is not None:
        V = (item.mesh.vertices - item.origin).astype(np.float32)
        view.geom = scene.add_mesh_simple(f"/items/{item.id}/geom", V, item.mesh.faces.astype(np.uint32), color=item.color,
                                          side="double", visible=item.visible)
    else:
        P = (item.cloud.points[item.display_idx] - item.origin).astype(np.float32)
        colors = item.heat if item.heat is not None else np.asarray(item.color, np.uint8)
        view.geom = scene.add_point_cloud(f"/items/{item.id}/geom", P, colors, point_size=item.point_size,
                                          precision="float32", point_shape="circle", visible=item.visible)


def place(view: ItemView, D: np.ndarray) -> None:
    view.node.wxyz = wxyz(D[:3, :3])
    view.node.position = D[:3, 3]


def heat_colors(result, item, rng: float) -> np.ndarray:
    """Per displayed point RGB (uint8) of an inspected scan, the report's colour map."""
    from ..report.figures import deviation_colors

    return (deviation_colors(result.deviations[item.display_idx], result.tolerance, rng) * 255).astype(np.uint8)


def histogram(dev: np.ndarray, tol, rng: float):
    """The deviation histogram as a plotly figure: the same bins and colours as the report's."""
    import plotly.graph_objects as go

    from ..report.figures import histogram_bins

    centers, counts, colors, width = histogram_bins(dev, tol, rng)
    hexes = ["#%02x%02x%02x" % tuple(int(round(255 * c)) for c in rgb) for rgb in colors]
    fig = go.Figure(go.Bar(x=centers, y=counts, marker_color=hexes, width=width))
    for v in (tol.lower, tol.upper):
        fig.add_vline(x=v, line_dash="dash", line_color="black")
    fig.update_layout(margin=dict(l=10, r=10, t=24, b=10), title=dict(text="deviation histogram", font=dict(size=12)),
                      showlegend=False, bargap=0, height=260)
    return fig


def verdict_text(r) -> str:
    """The inspection panel's verdict, reason and statistics (markdown)."""
    head = f"### {'PASS' if r.verdict == 'pass' else 'FAIL' if r.verdict == 'fail' else 'FAILED'}"
    body = [head, r.reason]
    s = r.stats
    if s is not None and r.ok:
        body.append(
            f"n {s.n:,} · mean {s.mean:+.4g} · std {s.std:.4g} · RMS {s.rms:.4g}  \n"
            f"min {s.min:+.4g} · max {s.max:+.4g} · p05 {s.p05:+.4g} · p95 {s.p95:+.4g}  \n"
            f"within {s.within_tolerance_pct:.2f}% · above {s.above_pct:.2f}% · below {s.below_pct:.2f}%"
        )
        body.append(f"fit: {r.fit.inlier_fraction * 100:.1f}% inliers, RMS {r.fit.rms:.4g}" if r.fit else "")
    return "\n\n".join(b for b in body if b)


def stitch_text(r) -> str:
    lines = [f"**{r.status.upper()}**: {r.reason}"]
    lines += [f"- {s.name}: **{s.status}**, {s.reason}" for s in r.scans if s.status != "placed"]
    kept = sum(e.status == "kept" for e in r.edges)
    if r.multiview:
        lines.append(f"{kept} pairs kept, {sum(e.status == 'rejected' for e in r.edges)} rejected; "
                     f"multi-view residual {r.multiview.rmse_after:.4g}")
    lines += [f"- rejected {e.source} -> {e.target}: {e.reason}" for e in r.edges if e.status == "rejected"]
    lines.append(f"{r.timings['total_s']:.1f} s")
    return "\n\n".join(lines)


def camera_for(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, look-at) framing display-frame points from the front-right, above."""
    c = 0.5 * (points.min(0) + points.max(0))
    r = float(np.linalg.norm(np.ptp(points, axis=0))) or 1.0
    d = np.array([0.6, -1.0, 0.7])
    return c + d / np.linalg.norm(d) * 1.15 * r, c
