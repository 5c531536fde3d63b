"""The feature, GD&T and size tables of a report (HTML, PDF) and features.csv."""

from __future__ import annotations

import csv
from pathlib import Path

from scanqc.app.report.pages import VERDICT_FILL
from scanqc.app.report.table import table

_FORM_KEYS = ("flatness", "cylindricity", "sphericity", "form")


def _f(v, fmt: str = "%.4f") -> str:
    return "" if v is None else fmt % v


def _size(d: dict | None) -> float | None:
    if not d:
        return None
    return d.get("diameter", d.get("half_angle"))


def feature_rows(summ: dict) -> list[list[str]]:
    """The features the drawing's characteristics are on (all of them, measured or not, are in features.csv)."""
    from scanqc.app.report.names import ascii_text, feature_names

    named = feature_names(summ)
    on = {i for g in (*summ.get("gdt", []), *summ.get("dimensions", [])) for i in g["features"]}
    rows = []
    for f in summ.get("features", []):
        if on and f["id"] not in on:
            continue
        m, dev, u = f.get("measured") or {}, f.get("deviation") or {}, f.get("uncertainty") or {}
        form = next((m[k] for k in _FORM_KEYS if k in m), None)
        rows.append(
            [
                ascii_text(named[f["id"]]),
                " ".join(map(str, f["faces"])),
                str(f["n_points"]),
                _f(_size(f["nominal"])),
                _f(_size(m)),
                _f(dev.get("size"), "%+.4f"),
                _f(dev.get("location"), "%+.4f"),
                _f(form),
                _f(2 * u["diameter"] if "diameter" in u else None),
            ]
        )
    return rows


FEATURE_HEAD = [
    "feature",
    "B-rep faces",
    "points",
    "nominal size",
    "measured size",
    "size deviation",
    "location deviation",
    "form (min. zone)",
    "U size (k=2)",
]
GDT_HEAD = ["item", "frame", "method", "zone applied", "measured", "U (k=2)", "verdict"]
DIM_HEAD = ["dimension", "method", "nominal", "limits", "measured", "two-point min..max", "U (k=2)", "verdict"]


def gdt_rows(summ: dict) -> list[list[str]]:
    from scanqc.app.report.names import frame_ascii

    rows = []
    for g in summ.get("gdt", []):
        tol = g.get("tolerance_applied", g["tolerance"])
        rows.append(
            [
                g["name"],
                frame_ascii(g),
                (g.get("method") or "") + (" on supplemental geometry" if g.get("supplemental") else ""),
                _f(tol) + (" (with bonus)" if tol != g["tolerance"] else ""),
                _f(g["measured"]),
                _f(2 * g["uncertainty"] if g["uncertainty"] is not None else None),
                g["verdict"].upper(),
            ]
        )
    return rows


def dimension_rows(summ: dict) -> list[list[str]]:
    rows = []
    for d in summ.get("dimensions", []):
        lim = "" if d["lower"] is None else f"{d['nominal'] - d['lower']:.4f} .. {d['nominal'] + d['upper']:.4f}"
        rows.append(
            [
                d["name"],
                d.get("method") or "",
                _f(d["nominal"]),
                lim,
                _f(d["measured"]),
                "" if not d.get("local") else f"{d['local'][0]:.4f} .. {d['local'][1]:.4f}",
                _f(2 * d["uncertainty"] if d["uncertainty"] is not None else None),
                d["verdict"].upper(),
            ]
        )
    return rows


def tables(summ: dict) -> dict:
    """Template context: the three tables (empty lists for a part without B-rep features)."""
    return {
        "feature_head": FEATURE_HEAD,
        "feature_rows": feature_rows(summ),
        "gdt_head": GDT_HEAD,
        "gdt_rows": gdt_rows(summ),
        "dim_head": DIM_HEAD,
        "dim_rows": dimension_rows(summ),
        "decision_rule": summ.get("decision_rule", "simple"),
        "gdt_notes": summ.get("part_notes", []),
    }


def view_labels(result) -> list[tuple[str, object]]:
    """(text, CAD point) for the report's and the UI's views, one per feature that is a datum or fails an
    item of the drawing ("datum B", "diameter 1 FAIL", "datum B · diameter 1 FAIL"), at its scan points'
    centre: what an inspector reads on a drawing, never an internal feature id."""
    import numpy as np

    part = getattr(result, "part", None)
    if part is None or not result.ok:
        return []
    by_face = {fc: f for f in part.features for fc in f.faces}
    datums: dict = {}
    for a, faces in sorted(part.datum_faces.items()):
        for fid in dict.fromkeys(by_face[fc].id for fc in faces if fc in by_face):
            datums.setdefault(fid, []).append(a)
    failing: dict = {}
    for g in (*part.gdt, *part.dimensions):
        if g.verdict == "fail":
            for fid in dict.fromkeys(g.features):
                failing.setdefault(fid, []).append(g.name)
    out = []
    for f in part.features:
        if (f.id in datums or f.id in failing) and len(f.points):
            head = f"datum {''.join(datums[f.id])}" if f.id in datums else ""
            tail = f"{', '.join(failing[f.id])} FAIL" if f.id in failing else ""
            out.append((" · ".join(x for x in (head, tail) if x), np.asarray(result.points_cad[f.points].mean(0))))
    return out


def write_features_csv(path: Path, summ: dict) -> None:
    """One row per feature: id, type, faces, points, nominal and measured parameters, deviations."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "id",
                "type",
                "faces",
                "n_points",
                "nominal_size",
                "measured_size",
                "size_deviation",
                "location_deviation",
                "angle_deviation_deg",
                "form",
                "u_size",
                "u_location",
                "u_form",
                "note",
            ]
        )
        for f in summ.get("features", []):
            m, dev, u = f.get("measured") or {}, f.get("deviation") or {}, f.get("uncertainty") or {}
            form = next((m[k] for k in _FORM_KEYS if k in m), None)
            w.writerow(
                [
                    f["id"],
                    f["type"],
                    " ".join(map(str, f["faces"])),
                    f["n_points"],
                    _size(f["nominal"]),
                    _size(m),
                    dev.get("size"),
                    dev.get("location"),
                    dev.get("angle_deg"),
                    form,
                    u.get("diameter"),
                    u.get("location"),
                    u.get("form"),
                    f.get("reason", ""),
                ]
            )


def table_pages(ctx: dict) -> list:
    """PDF page drawers (each called with a page of :mod:`.pdfdoc` or :mod:`.mpldoc`) holding the
    GD&T, size and feature tables, 28 rows a page; none for a part without B-rep features."""
    blocks = [
        (
            "GD&T (failing first; decision rule: {})".format(ctx.get("decision_rule", "simple")),
            ctx.get("gdt_head"),
            ctx.get("gdt_rows"),
        ),
        ("Toleranced sizes", ctx.get("dim_head"), ctx.get("dim_rows")),
        (
            "Features of the characteristics (all in features.csv)",
            ctx.get("feature_head"),
            ctx.get("feature_rows"),
        ),
    ]
    pages = []
    for title, head, rows in blocks:
        for start in range(0, len(rows or []), 28):
            pages.append(
                lambda page, title=title, head=head, chunk=rows[start : start + 28]: _table_page(
                    page, title, head, chunk, ctx["unit"]
                )
            )
    return pages


def _table_page(page, title: str, head: list, rows: list, unit: str) -> None:
    page.text(0.05, 0.95, f"{title} ({unit})", 12, bold=True)
    cells = [[(v if len(v) <= 60 else v[:58] + "..") for v in r] for r in rows]
    fills = {
        (i + 1, j): VERDICT_FILL.get(v, (0.933, 0.933, 0.933))
        for i, r in enumerate(cells)
        for j, v in enumerate(r)
        if j < len(head) and head[j] == "verdict"
    }
    table(page, 0.03, 0.92, 0.94, [head] + cells, 6, fills)
