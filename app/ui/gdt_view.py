"""The inspection's features and GD&T as the UI shows them: tables in the Inspect tab, the datum
letters in the view, and the feature under a callout. Plain functions (no viser), tested in pytest."""

from __future__ import annotations

from html import escape as esc

import numpy as np

import scanqc.app.report.names as names
from scanqc.app.words import VERDICT_HTML


def _v(x, fmt="%.4f") -> str:
    return "-" if x is None else fmt % x


CELL = "padding:2px 6px;border-bottom:1px solid #ddd;vertical-align:top"
BOX = "border:1px solid #333;padding:0 4px;margin-right:-1px;display:inline-block;white-space:nowrap"
SHADE = {"pass": "#d3f9d8", "fail": "#ffc9c9", "not proven": "#ffec99", "not evaluated": "#e9ecef"}


def _row(cells: list[str], head: bool = False) -> str:
    tag = "th" if head else "td"
    style = CELL + (";text-align:left;font-weight:600" if head else "")
    return "<tr>" + "".join(f'<{tag} style="{style}">{c}</{tag}>' for c in cells) + "</tr>"


def _table(head: list[str], rows: list[list[str]]) -> str:
    body = _row(head, True) + "".join(_row(r) for r in rows)
    return f'<table style="border-collapse:collapse;width:100%;font-size:12px;margin:4px 0 10px">{body}</table>'


def _verdict(v: str, why: str = "") -> str:
    small = f"<br><small>{esc(why)}</small>" if why and v == "not evaluated" else ""
    return f'<span style="background:{SHADE[v]};padding:1px 5px;border-radius:3px">{VERDICT_HTML[v]}</span>{small}'


def _frame(g: dict) -> str:
    boxes = "".join(f'<span style="{BOX}">{esc(c)}</span>' for c in names.frame_cells(g))
    mods = "".join("<br><small>all around</small>" for m in g.get("modifiers", []) if m == "all_around")
    return f'<span style="white-space:nowrap">{boxes}</span>' + mods


def _on(ids, named: dict) -> str:
    return "<br><small>on " + "; ".join(esc(named.get(i, i)) for i in ids) + "</small>" if ids else ""


def _on_supplemental(kinds) -> str:
    return f"<br><small>on supplemental geometry ({esc(', '.join(kinds))})</small>" if kinds else ""


def _pct(v) -> str:
    return "-" if v is None else ("past its limit" if v == float("inf") else f"{v:.0f}%")


def gdt_html(r, unit: str) -> str:
    """The drawing's characteristics as an inspector reads them (HTML: real table cells): each GD&T item with
    its feature control frame, measured value and U, the share of its zone used, the verdict; each size with its
    limits; the datums by their features' names. Empty without features."""
    part = getattr(r, "part", None)
    if part is None or not r.ok:
        return ""
    summ = part.to_dict()
    named = names.feature_names(summ)
    out = []
    if summ["gdt"]:
        rows = [
            [
                esc(g["name"])
                + (f"<br><small>by {esc(g['method'])}</small>" if g.get("method") else "")
                + (_on(g["features"], named) or _on_supplemental(g.get("supplemental", ()))),
                _frame(g),
                f"{_v(g['measured'])}<br><small>U {_v(2 * g['uncertainty'] if g['uncertainty'] else None)}</small>",
                _pct(names.tolerance_used(g)),
                _verdict(g["verdict"], g["reason"]),
            ]
            for g in summ["gdt"]
        ]
        out += [
            f"<b>GD&amp;T</b> ({esc(unit)}; decision rule: {esc(part.decision_rule)})",
            _table(["characteristic", "frame", "measured", "of zone", "verdict"], rows),
        ]
    if summ["dimensions"]:
        out += [
            f"<b>Sizes</b> ({esc(unit)})",
            _table(
                ["size", "nominal", "limits", "measured", "verdict"], [_size_row(d, named) for d in summ["dimensions"]]
            ),
        ]
    if part.datum_faces:
        by_face = {fc: f for f in summ["features"] for fc in f["faces"]}
        named_datums = [
            f"<b>{esc(a)}</b>: {esc(named[by_face[fs[0]]['id']])}"
            for a, fs in sorted(part.datum_faces.items())
            if fs and fs[0] in by_face
        ]
        out.append("<b>Datums</b> (labelled in the view): " + "; ".join(named_datums))
    out += [f"<p><i>{esc(n)}</i></p>" for n in part.notes]
    return '<div style="font-size:13px">' + "\n".join(out) + "</div>"


def _size_row(d: dict, named: dict) -> list[str]:
    lim = names.size_limits(d)
    limits = "-" if lim is None else f'<span style="white-space:nowrap">{lim[0]:.4f} to {lim[1]:.4f}</span>'
    dev = (
        ""
        if d["measured"] is None
        else f"<br><small>{d['measured'] - d['nominal']:+.4f}, {_pct(names.size_used(d))}</small>"
    )
    how = f"<br><small>by {esc(d['method'])}</small>" if d.get("method") else ""
    return [
        esc(d["name"]) + how + _on(d["features"], named),
        _v(d["nominal"]),
        limits,
        _v(d["measured"]) + dev,
        _verdict(d["verdict"], d["reason"]),
    ]


def features_markdown(r, unit: str, *, max_features: int = 200) -> str:
    """The measured features by name (the first ``max_features``; all of them in features.csv)."""
    part = getattr(r, "part", None)
    feats = [f for f in part.features if f.fit is not None] if part is not None and r.ok else []
    if not feats:
        return ""
    named = names.feature_names(part.to_dict())
    lines = [
        f"{len(feats)} measured of {len(part.features)} ({unit}; all in features.csv)",
        "",
        "| feature | size | deviation | form |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {named[f.id]} | {_v(f.fit.params.get('diameter'))} | {_v(_size_dev(f), '%+.4f')} | {_v(f.form)} |"
        for f in feats[:max_features]
    ]
    return "\n".join(lines)


def _size_dev(f):
    if "diameter" in f.nominal and "diameter" in f.fit.params:
        return float(f.fit.params["diameter"] - f.nominal["diameter"])
    if f.kind == "plane":
        return float((f.fit.params["point"] - f.nominal["point"]) @ f.nominal["normal"])
    return None


def datum_anchors(r) -> list[tuple[str, np.ndarray]]:
    """(label, CAD-frame point): the datums on their features and the failing features (as in the report)."""
    from scanqc.app.report.gdt import view_labels

    return view_labels(r)


def feature_of(r, index: int):
    """The measured feature a scan point belongs to, or None."""
    part = getattr(r, "part", None)
    if part is None:
        return None
    return next((f for f in part.features if f.fit is not None and len(f.points) and np.any(f.points == index)), None)


def feature_at(r, index: int) -> str:
    """The feature a scan point belongs to, in words (for a callout), or ''."""
    f = feature_of(r, index)
    if f is None:
        return ""
    size, nominal = f.fit.params.get("diameter"), f.nominal.get("diameter")
    what = f", measured ⌀{size:.4f}" if size is not None and nominal is not None else ""
    name = names.feature_names(r.part.to_dict()).get(f.id, f.id)
    return f"on {name} ({f.id}{what})"


def rim(points: np.ndarray, idx: np.ndarray, *, k: int = 8) -> np.ndarray:
    """The feature's edge: those of its scan points ``idx`` with a scan point of another feature (or none)
    among their ``k`` nearest. Drawn instead of the whole face, it marks the feature and leaves the map's
    colours inside it (a defect on the face) in view."""
    from scipy.spatial import cKDTree

    idx = np.asarray(idx, np.int64)
    if len(idx) <= k:
        return idx
    P = points[idx]
    lo, hi = P.min(0), P.max(0)
    pad = 0.05 * float(np.linalg.norm(hi - lo)) + 1e-12
    near = np.flatnonzero(np.all((points >= lo - pad) & (points <= hi + pad), axis=1))
    inside = np.isin(near, idx)
    _, nb = cKDTree(points[near]).query(P, k=k + 1)
    return idx[~np.all(inside[nb], axis=1)]
