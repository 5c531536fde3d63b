"""Trends of a plan's characteristics over its parts: the I-MR statistics, capability and Nelson
alarms of each (:func:`scanqc.app.production.spc.individuals`), as a JSON object, an interactive HTML page
(plotly, self-contained) and a PDF (matplotlib). Characteristics with alarms come first."""

from __future__ import annotations

import html
import math
from pathlib import Path

from scanqc.app.production.spc import individuals
from scanqc.app.production.store import ResultStore


def trends(store: ResultStore, plan: str) -> dict:
    """``{"plan", "parts": [...], "characteristics": [{name, values, lsl, usl, mean, sigma, ucl, lcl, cp, cpk,
    alarms}]}``, alarmed characteristics first, then by name."""
    parts, series = store.series(plan)
    if not parts:
        from scanqc.app.requests import RequestError

        known = ", ".join(store.plans()) or "none"
        raise RequestError(f"no results for plan {plan!r} in {store.path} (plans there: {known})")
    rows = []
    for name, s in series.items():
        c = individuals(s["values"], lsl=s["lsl"], usl=s["usl"], resolution_=s["resolution"]).to_dict()
        rows.append(
            {
                "name": name,
                "resolution": s["resolution"],
                **{k: _finite(v) for k, v in c.items() if k != "values"},
                "values": [_finite(v) for v in c["values"]],
            }
        )
    rows.sort(key=lambda r: (not r["alarms"], r["name"]))
    return {
        "plan": plan,
        "parts": [{k: p[k] for k in ("part", "scan", "time", "status", "verdict", "plan_version")} for p in parts],
        "characteristics": rows,
    }


def _finite(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def write_trends(t: dict, out: Path) -> dict:
    """trends.html and trends.pdf into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _html(t, out / "trends.html")
    _pdf(t, out / "trends.pdf")
    return {"html": str(out / "trends.html"), "pdf": str(out / "trends.pdf")}


def _figure(c: dict, labels: list[str]):
    import plotly.graph_objects as go

    x = list(range(1, len(c["values"]) + 1))
    fig = go.Figure(go.Scatter(x=x, y=c["values"], mode="lines+markers", name=c["name"], text=labels))
    lines = [
        ("mean", c["mean"], "black"),
        ("UCL", c["ucl"], "firebrick"),
        ("LCL", c["lcl"], "firebrick"),
        ("USL", c["usl"], "darkorange"),
        ("LSL", c["lsl"], "darkorange"),
    ]
    for label, y, colour in lines:
        if y is not None:
            fig.add_hline(
                y=y,
                line_dash="dot" if label in ("UCL", "LCL") else "dash",
                line_color=colour,
                annotation_text=label,
                annotation_position="right",
            )
    for a in c["alarms"]:
        fig.add_vline(x=a["index"] + 1, line_color="red", opacity=0.3)
    fig.update_layout(
        height=260,
        margin=dict(l=40, r=60, t=30, b=30),
        title=dict(text=c["name"], font=dict(size=13)),
        xaxis_title="part",
        showlegend=False,
    )
    return fig


def _html(t: dict, path: Path) -> None:
    labels = [p["part"] for p in t["parts"]]
    blocks = []
    for k, c in enumerate(t["characteristics"]):
        cap = " ".join(f"{n} {c[n]:.3g}" for n in ("cp", "cpk") if c[n] is not None) or "no specification limits"
        al = "; ".join(f"part {a['index'] + 1}: {a['rule']}" for a in c["alarms"]) or "no alarms"
        blocks.append(
            f"<h3>{html.escape(c['name'])}</h3><p>mean {c['mean']:.6g}, sigma {c['sigma']:.3g}, {cap}; "
            f"<b>{html.escape(al)}</b></p>" + _figure(c, labels).to_html(full_html=False, include_plotlyjs=k == 0)
        )
    head = (
        f"<h1>Trends: {html.escape(t['plan'])}</h1><p>{len(t['parts'])} parts, {len(t['characteristics'])} "
        "characteristics</p>"
    )
    path.write_text(
        f"<!doctype html><html><head><meta charset='utf-8'><title>Trends {html.escape(t['plan'])}</title></head>"
        f"<body style='font-family:sans-serif'>{head}{''.join(blocks)}</body></html>",
        encoding="utf-8",
    )


def _pdf(t: dict, path: Path, per_page: int = 6) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    cs = t["characteristics"]
    with PdfPages(path, metadata={"Title": f"ScanQC trends: {t['plan']}"}) as pdf:
        for s in range(0, max(len(cs), 1), per_page):
            fig, axes = plt.subplots(per_page, 1, figsize=(8.27, 11.69), squeeze=False)
            for ax, c in zip(axes.ravel(), cs[s : s + per_page]):
                y = [math.nan if v is None else v for v in c["values"]]
                ax.plot(range(1, len(y) + 1), y, "o-", ms=3, lw=1)
                for v, colour, ls in (
                    (c["mean"], "k", "-"),
                    (c["ucl"], "r", ":"),
                    (c["lcl"], "r", ":"),
                    (c["usl"], "C1", "--"),
                    (c["lsl"], "C1", "--"),
                ):
                    if v is not None:
                        ax.axhline(v, color=colour, ls=ls, lw=0.8)
                for a in c["alarms"]:
                    ax.axvline(a["index"] + 1, color="red", alpha=0.3)
                rules = ", ".join(sorted({a["rule"] for a in c["alarms"]})) or "no alarms"
                ax.set_title(f"{c['name']}: {rules}", fontsize=8)
                ax.tick_params(labelsize=7)
            for ax in axes.ravel()[len(cs[s : s + per_page]) :]:
                ax.set_visible(False)
            fig.tight_layout()
            pdf.savefig(fig)
            plt.close(fig)
