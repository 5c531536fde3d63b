"""The inspection's features and GD&T as the UI shows them: tables in the Inspect tab, the datum
letters in the view, and the feature under a callout. Plain functions (no viser), tested in pytest."""

from __future__ import annotations

import numpy as np

from scanqc.app.words import VERDICT_CELLS


def _v(x, fmt="%.4f") -> str:
    return "-" if x is None else fmt % x


def gdt_markdown(r, unit: str) -> str:
    """GD&T items, sizes (failing first, as the report) and the datums; empty without features."""
    part = getattr(r, "part", None)
    if part is None or not r.ok:
        return ""
    lines = []
    if part.gdt:
        lines += [
            f"**GD&T** ({unit}; rule: {part.decision_rule})",
            "",
            "| item | tol | datums | measured | U | verdict |",
            "|---|---|---|---|---|---|",
        ]
        lines += [_gdt_row(g) for g in part.gdt]
    if part.dimensions:
        lines += ["", f"**Sizes** ({unit})", "", "| size | nominal | measured | verdict |", "|---|---|---|---|"]
        lines += [
            f"| {d.name} | {_v(d.nominal)} | {_v(d.measured)} | {VERDICT_CELLS[d.verdict]} |" for d in part.dimensions
        ]
    if part.datum_faces:
        by_face = {fc: f for f in part.features for fc in f.faces}
        named = [
            f"{a} on {by_face[fs[0]].id} ({by_face[fs[0]].kind})"
            for a, fs in sorted(part.datum_faces.items())
            if fs[0] in by_face
        ]
        lines += ["", "**Datums** (labelled in the view): " + ", ".join(named)]
    for n in part.notes:
        lines += ["", f"*{n}*"]
    return "\n".join(lines)


def features_markdown(r, unit: str, *, max_features: int = 200) -> str:
    """The measured features (the first ``max_features``; all of them in features.csv)."""
    part = getattr(r, "part", None)
    feats = [f for f in part.features if f.fit is not None] if part is not None and r.ok else []
    if not feats:
        return ""
    lines = [
        f"{len(feats)} measured of {len(part.features)} ({unit}; all in features.csv)",
        "",
        "| feature | type | size | deviation | form |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {f.id} | {f.kind} | {_v(f.fit.params.get('diameter'))} | {_v(_size_dev(f), '%+.4f')} | {_v(f.form)} |"
        for f in feats[:max_features]
    ]
    return "\n".join(lines)


def _gdt_row(g) -> str:
    datums = "\\|".join(g.datums) or "-"  # A\|B\|C: a pipe inside a markdown table cell is escaped
    u = 2 * g.uncertainty if g.uncertainty is not None else None
    limit = g.tolerance_applied if g.tolerance_applied is not None else g.tolerance
    return f"| {g.name} | {_v(limit)} | {datums} | {_v(g.measured)} | {_v(u)} | {VERDICT_CELLS[g.verdict]} |"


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
    what = f" d {size:.4f} (nominal {nominal:.4f})" if size is not None and nominal is not None else ""
    return f"on {f.id} ({f.kind}{what}, faces {' '.join(map(str, f.faces))})"
