"""Trends of a plan's characteristics over its parts: the I-MR statistics, capability and Nelson
alarms of each (:func:`scanqc.app.production.spc.individuals`), as a JSON object, an interactive HTML page
(plotly, self-contained) and a PDF (matplotlib). Characteristics with alarms come first."""

from __future__ import annotations

import html
import math
import re
from pathlib import Path

from scanqc.app.production.spc import individuals
from scanqc.app.production.store import ResultStore


def natural(name: str) -> tuple:
    """A sort key that reads numbers as numbers: F2 before F10, diameter 9 before diameter 10."""
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t.lower()) for t in re.findall(r"\d+|\D+", name))


def part_labels(parts: list[dict]) -> list[str]:
    """Each part's name or serial as the x axis shows it; a serial inspected twice is told apart (#2)."""
    seen: dict[str, int] = {}
    out = []
    for p in parts:
        seen[p["part"]] = seen.get(p["part"], 0) + 1
        out.append(p["part"] if seen[p["part"]] == 1 else f"{p['part']} #{seen[p['part']]}")
    return out


def out_of_spec(values, lsl, usl) -> list[int]:
    """The parts (indices) whose value lies outside its specification limits: not an SPC alarm (a stable
    process can make bad parts), but a rejected part, and it must stand out."""
    return [
        k
        for k, v in enumerate(values)
        if v is not None and ((usl is not None and v > usl) or (lsl is not None and v < lsl))
    ]


def trends(store: ResultStore, plan: str) -> dict:
    """``{"plan", "parts": [...], "characteristics": [{name, unit, values, lsl, usl, mean, sigma, ucl, lcl, cp,
    cpk, alarms, out_of_spec}]}``: the drawing's items first in the drawing's order, then the surface, the plan's
    callouts and regions, the features; names in natural order within each."""
    parts, series = store.series(plan)
    if not parts:
        from scanqc.app.requests import RequestError

        known = ", ".join(store.plans()) or "none"
        raise RequestError(f"no results for plan {plan!r} in {store.path} (plans there: {known})")
    rows = []
    for name, s in series.items():
        c = individuals(s["values"], lsl=s["lsl"], usl=s["usl"], resolution_=s["resolution"]).to_dict()
        values = [_finite(v) for v in c["values"]]
        rows.append(
            {
                "name": name,
                "unit": s.get("unit") or "",
                "rank": s.get("rank") or 0,
                "resolution": s["resolution"],
                **{k: _finite(v) for k, v in c.items() if k != "values"},
                "values": values,
                "out_of_spec": out_of_spec(values, s["lsl"], s["usl"]),
            }
        )
    rows.sort(key=lambda r: (r["rank"] // 10_000, natural(r["name"]) if r["rank"] >= 30_000 else r["rank"]))
    labels = part_labels(parts)
    return {
        "plan": plan,
        "parts": [
            {**{k: p[k] for k in ("part", "scan", "time", "status", "verdict", "plan_version")}, "label": lab}
            for p, lab in zip(parts, labels)
        ],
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


def figure(c: dict, labels: list[str]):
    """A characteristic's run chart: one point per part, the parts by their serials, the value's unit on the y
    axis, the control and specification limits, and the parts out of specification marked red."""
    import plotly.graph_objects as go

    y = c["values"]
    fig = go.Figure(go.Scatter(x=labels, y=y, mode="lines+markers", name=c["name"], hovertext=labels))
    bad = c.get("out_of_spec", [])
    if bad:
        fig.add_trace(
            go.Scatter(
                x=[labels[k] for k in bad],
                y=[y[k] for k in bad],
                mode="markers",
                marker=dict(color="red", size=12, symbol="x"),
                name="out of specification",
            )
        )
    lines = [
        ("mean", c["mean"], "black"),
        ("UCL", c["ucl"], "firebrick"),
        ("LCL", c["lcl"], "firebrick"),
        ("USL", c["usl"], "darkorange"),
        ("LSL", c["lsl"], "darkorange"),
    ]
    for label, v, colour in lines:
        if v is not None:
            fig.add_hline(
                y=v,
                line_dash="dot" if label in ("UCL", "LCL") else "dash",
                line_color=colour,
                annotation_text=label,
                annotation_position="right",
            )
    for a in c["alarms"]:
        fig.add_vline(x=a["index"], line_color="red", opacity=0.3)
    unit = c.get("unit") or ""
    fig.update_layout(
        height=280,
        margin=dict(l=50, r=60, t=56, b=40),
        title=dict(text=c["name"], font=dict(size=13), x=0.0, xanchor="left", y=0.98),
        xaxis=dict(title="part (serial)", type="category"),
        yaxis=dict(title=unit or "value"),
        modebar=dict(orientation="v"),  # down the right side: never over the title
        showlegend=False,
    )
    return fig


def _html(t: dict, path: Path) -> None:
    labels = [p["label"] for p in t["parts"]]
    blocks = []
    for k, c in enumerate(t["characteristics"]):
        cap = " ".join(f"{n} {c[n]:.3g}" for n in ("cp", "cpk") if c[n] is not None) or "no specification limits"
        al = "; ".join(f"{labels[a['index']]}: {a['rule']}" for a in c["alarms"]) or "no alarms"
        if c["out_of_spec"]:
            al += "; out of specification: " + ", ".join(labels[k] for k in c["out_of_spec"])
        blocks.append(
            f"<h3>{html.escape(c['name'])}</h3><p>mean {c['mean']:.6g}, sigma {c['sigma']:.3g}, {cap}; "
            f"<b>{html.escape(al)}</b></p>" + figure(c, labels).to_html(full_html=False, include_plotlyjs=k == 0)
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
                bad = c.get("out_of_spec", [])
                ax.plot([k + 1 for k in bad], [y[k] for k in bad], "x", color="red", ms=8, mew=2)
                ax.set_xticks(range(1, len(y) + 1), [p["label"] for p in t["parts"]], fontsize=6, rotation=30)
                ax.set_ylabel(c.get("unit") or "value", fontsize=7)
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
                if bad:
                    rules += f"; {len(bad)} out of specification"
                ax.set_title(f"{c['name']}: {rules}", fontsize=8)
                ax.tick_params(labelsize=7)
            for ax in axes.ravel()[len(cs[s : s + per_page]) :]:
                ax.set_visible(False)
            fig.tight_layout()
            pdf.savefig(fig)
            plt.close(fig)
