"""What the Compare tab shows of a comparison, in words and pictures (no viser): the summary, the legend's
text and colour bar."""

from __future__ import annotations

import numpy as np

from scanqc.app.words import PROBLEM_WORDS


def summary_markdown(r, ref_name: str, cmp_name: str) -> str:
    head = f"**{r.method.upper()}** of *{cmp_name}* against *{ref_name}*"
    if not r.ok:
        code = r.problems[0].code if r.problems else ""
        return f"{head}\n\n**NOT COMPARED**: {PROBLEM_WORDS.get(code, '')} ({r.reason})"
    s = r.stats()
    lines = [
        head,
        f"{s['n']:,} distances ({s['without']:,} rows without one): mean {s['mean']:+.4g}, std {s['std']:.4g}, "
        f"p05 {s['p05']:+.4g}, p95 {s['p95']:+.4g}, min {s['min']:+.4g}, max {s['max']:+.4g}",
    ]
    if r.significant_pct is not None:
        lines.append(f"**Significant change: {r.significant_pct:.2f} %** of the rows, {len(r.regions)} region(s)")
    p = r.parameters
    shown = [
        k for k in ("projection_scale", "normal_scales", "max_depth", "core_spacing", "registration_error") if k in p
    ]
    rows = [f"| {k} | {_v(p[k])}{' (from the data)' if k in p.get('suggested', ()) else ''} |" for k in shown]
    if r.alignment:
        rows.append(f"| alignment | {r.alignment['method']}, rms {r.alignment['rms']:.4g} |")
    if rows:
        lines.append("| parameter | value |\n|---|---|\n" + "\n".join(rows))
    return "\n\n".join(lines)


def _v(v) -> str:
    if isinstance(v, (list, tuple)):
        return ", ".join(f"{x:.4g}" for x in v)
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def legend_markdown(r) -> str:
    from scanqc.app.report.compare import caption

    text = caption(r)
    if r.lod is not None and np.isfinite(r.lod).any():
        lod = r.lod[np.isfinite(r.lod)]
        text += f"\n\nLevel of detection (LoD95): median {np.median(lod):.4g}, from {lod.min():.4g} to {lod.max():.4g}."
    return text


def colorbar(r) -> np.ndarray:
    from scanqc.app.report.compare import band, color_range, legend
    from scanqc.app.report.figures import colorbar_image

    return colorbar_image(band(r), color_range(r), what=legend(r))
