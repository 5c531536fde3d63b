"""What the tab shows in 3-D and in its charts: an item's node and geometry (float32 around the
workspace origin, moved by its node transform so a new pose never resends points), heatmap
colours, and the histogram figure from the report's own bins."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scanqc.app.words import VERDICT_WORDS, plain_words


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
    detail: object = None  # the full-resolution points in view (scanqc.app.ui.lod), under the same node
    count: object = None  # the panel's line saying how many points there are and how many are drawn
    detail_idx: object = None  # the indices the detail shows


def draw(scene, item, D: np.ndarray) -> ItemView:
    """A frame node at display pose ``D`` with the item's geometry under it."""
    view = ItemView(node=scene.add_frame(f"/items/{item.id}", show_axes=False, wxyz=wxyz(D[:3, :3]), position=D[:3, 3]))
    draw_geom(scene, item, view)
    return view


def draw_geom(scene, item, view: ItemView) -> None:
    if item.mesh is not None:
        V = (item.mesh.vertices - item.origin).astype(np.float32)
        view.geom = scene.add_mesh_simple(
            f"/items/{item.id}/geom",
            V,
            item.mesh.faces.astype(np.uint32),
            color=item.color,
            side="double",
            visible=item.visible,
        )
    else:
        P = (item.cloud.points[item.display_idx] - item.origin).astype(np.float32)
        colors = item.heat if item.heat is not None else shaded(item, P)
        view.geom = scene.add_point_cloud(
            f"/items/{item.id}/geom",
            P,
            colors,
            point_size=item.point_size,
            precision="float32",
            point_shape="circle",
            visible=item.visible,
        )


LIGHT = np.array([0.35, -0.55, 0.76])  # from the front-right, above (the isometric view's side)


def shaded(item, P: np.ndarray) -> np.ndarray:
    """A plain-coloured scan lit by its normals (Lambert, two-sided), so its shape reads without the CAD
    behind it; a heatmap is never shaded (its colours are the measurement)."""
    if item.shade is None or len(item.shade) != len(P):
        item.shade = _light(P)
    return np.clip(np.asarray(item.color, float)[None, :] * item.shade[:, None], 0, 255).astype(np.uint8)


def shaded_points(item, P: np.ndarray) -> np.ndarray:
    """:func:`shaded` for other points of the item (its level of detail), not kept."""
    return np.clip(np.asarray(item.color, float)[None, :] * _light(P)[:, None], 0, 255).astype(np.uint8)


def _light(P: np.ndarray) -> np.ndarray:
    try:
        from scanqc.registration.cloud.normals import estimate_normals

        n = estimate_normals(np.asarray(P, dtype=np.float64), None, max_nn=16)
        return 0.45 + 0.55 * np.abs(n @ (LIGHT / np.linalg.norm(LIGHT)))
    except Exception:
        return np.ones(len(P))


def draw_detail(scene, item, view: ItemView, idx, colors) -> None:
    """The item's level of detail (:mod:`.lod`): its points ``idx`` drawn over its subset, or none."""
    if view.detail is not None:
        view.detail.remove()
        view.detail = None
    if idx is None or not len(idx):
        return
    P = (item.cloud.points[idx] - item.origin).astype(np.float32)
    view.detail = scene.add_point_cloud(
        f"/items/{item.id}/detail",
        P,
        colors,
        point_size=item.point_size,
        precision="float32",
        point_shape="circle",
        visible=item.visible,
    )


def place(view: ItemView, D: np.ndarray) -> None:
    view.node.wxyz = wxyz(D[:3, :3])
    view.node.position = D[:3, 3]


def heat_colors(result, item, rng: float) -> np.ndarray:
    """Per displayed point RGB (uint8) of an inspected scan, the report's colour map."""
    from scanqc.app.report.figures import deviation_colors_u8

    return deviation_colors_u8(result.deviations[item.display_idx], result.tolerance, rng)


def preview_heat(view: ItemView, D: np.ndarray, dev: np.ndarray, tol, rng: float) -> None:
    """An inspection's map drawn early (``inspect``'s preview): the displayed points' deviations ``dev``
    as colours, the scan placed on the CAD at display pose ``D``; the result, when it comes, draws it for good."""
    from scanqc.app.report.figures import deviation_colors_u8

    view.geom.colors = deviation_colors_u8(dev, tol, rng)
    place(view, D)


def histogram(dev: np.ndarray, tol, rng: float, *, unit: str = ""):
    """The deviation histogram as a plotly figure: the same bins and colours as the report's."""
    import plotly.graph_objects as go

    from scanqc.app.report.figures import histogram_bins

    centers, counts, colors, width = histogram_bins(dev, tol, rng)
    hexes = ["#{:02x}{:02x}{:02x}".format(*tuple(int(round(255 * c)) for c in rgb)) for rgb in colors]
    fig = go.Figure(go.Bar(x=centers, y=counts, marker_color=hexes, width=width))
    for v in (tol.lower, tol.upper):
        fig.add_vline(x=v, line_dash="dash", line_color="black")
    fig.update_layout(
        margin=dict(l=10, r=10, t=24, b=10),
        title=dict(text="deviation histogram", font=dict(size=12)),
        showlegend=False,
        bargap=0,
        height=260,
        xaxis=dict(title=dict(text=f"deviation ({unit})" if unit else "deviation", font=dict(size=10))),
        yaxis=dict(title=dict(text="points", font=dict(size=10))),
    )
    return fig


def unit_of(r) -> str:
    return r.units.get("cad_units") or "CAD units"


def status_line(r, scan_name: str, cad_name: str, part: str = "") -> str:
    """The one current verdict (top of the panel): always what the panel shows now, and of which part."""
    if r is None:
        return "**No inspection yet.** Load a scan and its CAD, then *Run inspection*."
    word = VERDICT_WORDS[r.verdict]
    who = f"part **{part}** ({scan_name})" if part else scan_name
    if not r.ok:
        return f"**{word}**: {who} against {cad_name}. {plain_words(r.problems)}"
    t, s = r.tolerance, r.stats
    return (
        f"**{word}**: {who} against {cad_name}: {s.within_tolerance_pct:.2f}% within [{t.lower:g}, {t.upper:g}] "
        f"{unit_of(r)} (pass at {r.pass_pct:g}%)"
    )


def verdict_text(r) -> str:
    """The inspection panel's verdict and statistics (markdown); the raw reason goes in :func:`details_text`."""
    body = [f"### {VERDICT_WORDS[r.verdict]}"]
    s, u = r.stats, unit_of(r)
    if not r.ok:
        body.append(plain_words(r.problems))
    elif s is not None:
        body.append(
            f"{s.within_tolerance_pct:.2f}% of {s.n:,} points within [{r.tolerance.lower:g}, {r.tolerance.upper:g}] "
            f"{u} "
            f"(pass at {r.pass_pct:g}%)  \n"
            f"mean {s.mean:+.4g} · std {s.std:.4g} · RMS {s.rms:.4g} {u}  \n"
            f"min {s.min:+.4g} · max {s.max:+.4g} · p05 {s.p05:+.4g} · p95 {s.p95:+.4g} {u}  \n"
            f"above {s.above_pct:.2f}% · below {s.below_pct:.2f}%"
        )
        body.append(excursion_text(r))
    return "\n\n".join(b for b in body if b)


def excursion_text(r) -> str:
    """The largest deviation beyond the band, in multiples of the limit it passes ("" when none does): a part
    can pass on its share within the band with a defect several times the tolerance, and that must show."""
    s, t, u = r.stats, r.tolerance, unit_of(r)
    sides = [
        (s.max / t.upper, s.max, "upper") if t.upper > 0 and s.max > t.upper else None,
        (s.min / t.lower, s.min, "lower") if t.lower < 0 and s.min < t.lower else None,
    ]
    worst = max((x for x in sides if x is not None), default=None)
    if worst is None:
        return ""
    ratio, value, side = worst
    tail = " (the part passes on its share within the band)" if r.verdict == "pass" else ""
    return f"**Largest deviation {value:+.4g} {u}: {ratio:.1f}x the {side} limit**{tail}"


def details_text(r) -> str:
    lines = [f"Reason: {r.reason}"]
    if r.fit:
        lines.append(
            f"Fit: {r.fit.inlier_fraction * 100:.1f}% inliers, RMS {r.fit.rms:.4g} {unit_of(r)}, {r.fit.iterations} "
            "iterations"
        )
    if r.alignment is not None:
        a = r.alignment
        lines.append(f"Global alignment: {a.status}, fitness {a.fitness:.3f}, overlap {a.overlap:.3f}")
    elif r.symmetry.has("as_given"):
        lines.append("Global alignment: skipped, the scan already lay on the CAD as given")
    return "  \n".join(lines)


def region_label(k: int, g, unit: str) -> str:
    return f"R{k + 1} {g.kind} {g.max_deviation:+.4g} {unit}"


def stitch_text(r) -> str:
    lines = [f"**{r.status.upper()}**: {r.reason}"]
    lines += [f"- {s.name}: **{s.status}**, {s.reason}" for s in r.scans if s.status != "placed"]
    kept = sum(e.status == "kept" for e in r.edges)
    if r.multiview:
        lines.append(
            f"{kept} pairs kept, {sum(e.status == 'rejected' for e in r.edges)} rejected; "
            f"multi-view residual {r.multiview.rmse_after:.4g}"
        )
    lines += [f"- rejected {e.source} -> {e.target}: {e.reason}" for e in r.edges if e.status == "rejected"]
    lines.append(f"{r.timings['total_s']:.1f} s")
    return "\n\n".join(lines)


VIEW_DIRECTIONS = {
    "isometric": (0.6, -1.0, 0.7),
    "top": (0.0, -1e-3, 1.0),
    "front": (0.0, -1.0, 0.0),
    "right": (1.0, 0.0, 0.0),
}


def camera_for(points: np.ndarray, view: str = "isometric") -> tuple[np.ndarray, np.ndarray]:
    """(position, look-at) framing display-frame points from a standard view (the report's four)."""
    c = 0.5 * (points.min(0) + points.max(0))
    r = float(np.linalg.norm(np.ptp(points, axis=0))) or 1.0
    d = np.array(VIEW_DIRECTIONS[view])
    return c + d / np.linalg.norm(d) * 1.15 * r, c


def legend_text(r, scan_name: str, rng: float) -> str:
    """What the heatmap's colours mean, in the CAD's unit (the legend over the 3-D view): the same steps as the
    colour bar (green only inside the band, yellow and light blue just outside it)."""
    from scanqc.app.report.figures import color_range

    u, t = unit_of(r), r.tolerance
    lo, hi = color_range(t, rng)
    return (
        f"**{scan_name}**, deviation from the CAD in {u}: green within the band [{t.lower:g}, {t.upper:g}] {u} "
        f"(paler toward its limits); beyond it yellow to red excess material (+), light to deep blue missing "
        f"material (-), up to the colour range [{lo:g}, {hi:g}] {u}; darker red or blue past that."
    )
