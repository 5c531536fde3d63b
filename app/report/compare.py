"""A comparison's report: report.html (self-contained) and report.pdf with the same content: what was
compared and how (every parameter, those suggested from the data marked), the statistics, the map of
distances, the map of significant change (M3C2: beyond the level of detection; C2C/C2M: beyond the
threshold), the histogram, and the regions of change. A failed comparison's report says why, no map."""

from __future__ import annotations

import base64
import datetime as _dt
import html
from pathlib import Path

import numpy as np

STYLE = (
    "body{font-family:sans-serif;max-width:1150px;margin:auto}table{border-collapse:collapse}"
    "td,th{border:1px solid #999;padding:2px 8px}img{max-width:100%}.failed{color:#b00}"
)
NONE_RGB = np.array([190, 190, 190], np.uint8)  # a row without a distance


def color_range(result) -> float:
    """Symmetric colour range: the larger of the 1st and 99th percentiles' magnitudes (and of the LoD)."""
    d = result.distance[np.isfinite(result.distance)]
    if len(d) == 0:
        return 1.0
    r = float(max(abs(np.percentile(d, 1)), abs(np.percentile(d, 99))))
    if result.lod is not None and np.isfinite(result.lod).any():
        r = max(r, 2.0 * float(np.nanmedian(result.lod)))
    return r if r > 0 else 1.0


def band(result):
    """The band the legend and the histogram mark: +/- the median LoD (M3C2), the threshold (C2C/C2M), or a
    quarter of the colour range."""
    from scanqc.registration.inspection.statistics import Tolerance

    t = result.parameters.get("threshold")
    if result.lod is not None and np.isfinite(result.lod).any():
        t = float(np.nanmedian(result.lod))
    return Tolerance.symmetric(float(t) if t else color_range(result) / 4)


def distance_colors(result) -> np.ndarray:
    """(N, 3) uint8: the report's colour map of the distances, grey where there is none."""
    from scanqc.app.report.figures import deviation_colors_u8

    d = np.nan_to_num(result.distance, nan=0.0)
    rgb = deviation_colors_u8(d, band(result), color_range(result))
    rgb[~np.isfinite(result.distance)] = NONE_RGB
    return rgb


def _sig(result) -> np.ndarray | None:
    if result.significant is not None:
        return result.significant
    t = result.parameters.get("threshold")
    return None if t is None else np.abs(np.nan_to_num(result.distance)) > t


def pictures(result) -> dict[str, bytes]:
    """PNG maps (distances; significant change over the rest in grey) and the histogram."""
    from scanqc.app.report.maps import histogram_png, views_png

    unit = result.parameters.get("unit", "")
    has = np.isfinite(result.distance)
    P, d, tol, rng = result.points[has], result.distance[has], band(result), color_range(result)
    say = legend(result)
    out = {
        "map": views_png(P, d, tol, rng=rng, unit=unit, legend=say),
        "hist": histogram_png(d, tol, rng=rng, unit=unit),
    }
    sig = _sig(result)
    if sig is not None:
        s = sig & has
        out["significant"] = views_png(
            result.points[s], result.distance[s], tol, cad_points=P, rng=rng, unit=unit, legend=say
        )
    return out


def caption(result) -> str:
    """The colour map in words: what green is, what the darker ends are."""
    tol, rng = band(result), color_range(result)
    what = legend(result).split(", ", 1)
    green = f"within +/-{tol.upper:.4g}" + (f" (the {what[1]})" if len(what) > 1 else "")
    return f"Colour: the {what[0]}, green {green}; darker beyond +/-{rng:.4g}; grey: no distance."


def legend(result) -> str:
    """What the colour bar's band is: the median level of detection (M3C2), the threshold, or a range."""
    name = f"{result.method.upper()} distance"
    if result.lod is not None:
        return f"{name}, level of detection (median LoD95)"
    return f"{name}, threshold" if result.parameters.get("threshold") else name


def _num(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (list, tuple)):
        return ", ".join(_num(x) for x in v)
    if isinstance(v, (bool, str)):
        return str(v)
    return f"{float(v):.6g}"


def rows(result, summ: dict) -> dict[str, list[list[str]]]:
    """The report's tables as text: parameters (suggested ones marked), statistics, regions."""
    p = result.parameters
    skip = {"suggested", "normal_scale_chosen"}
    params = [
        [k, _num(v) + (" (from the data)" if k in p.get("suggested", ()) else "")]
        for k, v in p.items()
        if k not in skip
    ]
    st = summ.get("stats") or {}
    stats = [[k, _num(v)] for k, v in st.items()]
    if summ.get("significant_pct") is not None:
        stats.append(["significant change", f"{summ['significant_pct']:.2f} %"])
    regions = [["region", "points", "area", "mean", "max", "centre"]] + [
        [r.label, str(r.n_points), _num(r.area), _num(r.mean), _num(r.max), _num(list(r.center))]
        for r in result.regions
    ]
    return {"parameters": params, "stats": stats, "regions": regions}


def _html_table(rows_: list[list[str]], head: bool = False) -> str:
    cells = []
    for i, r in enumerate(rows_):
        tag = "th" if head and i == 0 else "td"
        cells.append("<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in r) + "</tr>")
    return "<table>" + "".join(cells) + "</table>"


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{alt}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def write_html(path: Path, result, summ: dict, pics: dict) -> None:
    t = rows(result, summ)
    title = f"ScanQC comparison: {summ.get('compared', '')} against {summ.get('reference', '')}"
    body = [f"<h1>{html.escape(title)}</h1>"]
    status = "COMPARED" if result.ok else "NOT COMPARED"
    body.append(f"<p class='status {result.status}'><b>{status}</b>: {html.escape(result.reason)}</p>")
    body.append(
        f"<p>Method {result.method.upper()}, ScanQC {html.escape(str(summ.get('version')))}, "
        f"{_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}</p>"
    )
    body += ["<h2>Parameters</h2>", _html_table(t["parameters"])]
    if result.ok:
        body += ["<h2>Statistics of the distances</h2>", _html_table(t["stats"])]
        body += ["<h2>Distances</h2>", f"<p>{html.escape(caption(result))}</p>", _img(pics["map"], "map of distances")]
        body.append(_img(pics["hist"], "histogram"))
        if "significant" in pics:
            body += ["<h2>Significant change</h2>", _img(pics["significant"], "map of significant change")]
        body += ["<h2>Regions of significant change</h2>"]
        body.append(_html_table(t["regions"], head=True) if result.regions else "<p>None.</p>")
    head = f"<meta charset='utf-8'><title>{html.escape(title)}</title><style>{STYLE}</style>"
    page = f"<!doctype html><html><head>{head}</head><body>{''.join(body)}</body></html>"
    path.write_text(page, encoding="utf-8")


def write_pdf(path: Path, result, summ: dict, pics: dict) -> None:
    from scanqc.app.report.pdfdoc import Document, NotAscii

    try:
        _pdf(Document(), path, result, summ, pics)
    except NotAscii:
        from scanqc.app.report.mpldoc import Document as Drawn

        _pdf(Drawn(), path, result, summ, pics)


def _pdf(doc, path: Path, result, summ: dict, pics: dict) -> None:
    from scanqc.app.report.table import table

    t = rows(result, summ)
    p = doc.page()
    p.text(0.07, 0.95, f"ScanQC comparison ({result.method.upper()})", 14, bold=True)
    p.text(0.07, 0.925, f"{summ.get('compared', '')} against {summ.get('reference', '')}", 9)
    p.text(0.07, 0.9, ("COMPARED: " if result.ok else "NOT COMPARED: ") + result.reason[:110], 9, bold=True)
    y = table(p, 0.07, 0.87, 0.86, t["parameters"], 7)
    if result.ok:
        table(p, 0.07, y - 0.02, 0.5, t["stats"], 7)
        pages = [("Distances", pics["map"]), ("Significant change", pics.get("significant"))]
        for title, png in pages:
            if png is not None:
                q = doc.page()
                q.text(0.07, 0.95, title, 12, bold=True)
                q.image([0.05, 0.2, 0.9, 0.72], png)
        q = doc.page()
        q.text(0.07, 0.95, "Histogram", 12, bold=True)
        q.image([0.05, 0.68, 0.9, 0.25], pics["hist"])
        q.text(0.07, 0.63, "Regions of significant change", 12, bold=True)
        table(q, 0.07, 0.61, 0.86, t["regions"][:40], 7)
    doc.write(path, title="ScanQC comparison report", creator=f"ScanQC {summ.get('version')}")


def write_reports(result, summ: dict, folder: Path) -> None:
    pics = pictures(result) if result.ok else {}
    write_html(folder / "report.html", result, summ, pics)
    write_pdf(folder / "report.pdf", result, summ, pics)
