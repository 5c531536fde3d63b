"""report.pdf: the HTML report's content laid out on A4 pages: the cover (verdict, alignment,
statistics), the deviation maps, the histogram with the worst regions, callouts and the signature
block, the GD&T tables, sections. Written directly (:mod:`.pdfdoc`, standard fonts) when every
text is printable ASCII, else by matplotlib (:mod:`.mpldoc`, embedded fonts): the same layout."""

from __future__ import annotations

from scanqc.app.report.table import table


def _rgb(hex_color: str) -> tuple[float, float, float]:
    h = hex_color.lstrip("#")
    return tuple(int(h[i : i + 2], 16) / 255.0 for i in (0, 2, 4))


def write_pdf(path, ctx: dict, large_png: bytes, views_png: bytes, hist_png: bytes) -> None:
    """The same content as the HTML on A4 pages: a failed inspection gets the cover alone (NOT
    INSPECTED and why; no numbers to sign)."""
    from scanqc.app.report.pdfdoc import Document, NotAscii

    try:
        _write(Document(), path, ctx, large_png, views_png, hist_png)
    except NotAscii:  # a name or note the standard fonts cannot spell: matplotlib's embedded fonts can
        from scanqc.app.report.mpldoc import Document as Drawn

        _write(Drawn(), path, ctx, large_png, views_png, hist_png)


def _write(doc, path, ctx: dict, large_png: bytes, views_png: bytes, hist_png: bytes) -> None:
    pages = [lambda p: _cover(p, ctx)]
    if ctx["inspected"]:
        pages += [
            lambda p: _image_page(p, "Deviation map (isometric)", large_png, [0.03, 0.12, 0.94, 0.8]),
            lambda p: _image_page(p, "Deviation map (four views)", views_png, [0.05, 0.2, 0.9, 0.72]),
            lambda p: _regions_page(p, ctx, hist_png),
        ]
        from scanqc.app.report.gdt import table_pages

        pages += table_pages(ctx)
        pages += [
            lambda p, sec=sec: _image_page(p, f"Section {sec['name']}", sec["png_bytes"], [0.05, 0.25, 0.9, 0.65])
            for sec in ctx.get("sections", [])
        ]
        if ctx.get("bending"):
            pages += [
                lambda p: _image_page(
                    p, _wrap(ctx["bending"]["name"], 90), ctx["bending"]["png_bytes"], [0.05, 0.2, 0.9, 0.68]
                )
            ]
    for draw in pages:
        draw(doc.page())
    doc.write(path, title=f"ScanQC inspection report: {ctx['part']}", creator=f"ScanQC {ctx['version']}")


def _cover(page, ctx: dict) -> None:
    y = 0.95
    page.text(0.07, y, f"Inspection report: {ctx['part']}", 17, bold=True)
    y -= 0.035
    rows = [(k.replace("_file", "").capitalize(), ctx[k]) for k in ("scan_file", "cad_file", "date", "units")] + ctx[
        "meta"
    ]
    for k, v in rows:
        page.text(0.07, y, f"{k}: {v}", 8.5)
        y -= 0.019
    page.text(0.07, y, f"Software: ScanQC {ctx['version']}", 8.5)
    y -= 0.05
    color = {"pass": "#1a8f3c", "fail": "#c62828"}.get(ctx["verdict_class"], "#6d6d6d")
    page.label(0.07, y, ctx["verdict_text"], 20, color=(1, 1, 1), fill=_rgb(color), pad=6)
    y -= 0.035
    reason = _wrap(ctx["reason"], 105)
    page.text(0.07, y, reason, 8.5, va="top")
    y -= 0.05 + 0.0121 * reason.count("\n")
    if not ctx["inspected"]:
        page.text(
            0.07,
            y,
            _wrap(
                "The scan could not be fitted to the CAD with confidence, so there are no deviations, "
                "statistics or regions to report, and nothing to sign.",
                105,
            ),
            9,
            va="top",
        )
        return
    for w in ctx["warnings"]:
        text = _wrap("! " + w, 105)
        page.text(0.07, y, text, 8, color=_rgb("#b35900"), va="top")
        y -= 0.03 + 0.0114 * text.count("\n")
    y = _alignment_block(page, ctx, y - 0.01)
    page.text(0.07, y, f"Statistics ({ctx['unit']}; percentages of all points)", 12, bold=True)
    if ctx["stats"]:
        _stats_table(page, ctx["stats"], y - 0.02)


def _alignment_block(page, ctx: dict, y: float) -> float:
    page.text(0.07, y, "Alignment", 12, bold=True)
    y -= 0.022
    page.text(0.07, y, ctx["align"]["method"], 8.5)
    for k, v in ctx["align"]["rows"]:
        y -= 0.018
        page.text(0.07, y, f"{k}: {v}", 8.5)
    y -= 0.03
    page.text(0.07, y, "T_cad_scan:", 8.5)
    for row in ctx["T"]:
        y -= 0.017
        page.text(0.1, y, "   ".join(f"{v:+.8f}" for v in row), 8, mono=True)
    return y - 0.05


def _stats_table(page, stats, top: float) -> None:
    """The statistics as two pairs of rows (names shaded, values below)."""
    half = (len(stats) + 1) // 2
    pad = [""] * (2 * half - len(stats))
    cells = [
        [k for k, _ in stats[:half]],
        [v for _, v in stats[:half]],
        [k for k, _ in stats[half:]] + pad,
        [v for _, v in stats[half:]] + pad,
    ]
    grey = (0.933, 0.933, 0.933)
    table(page, 0.07, top, 0.86, cells, 8, {(r, c): grey for r in (0, 2) for c in range(half)})


def _image_page(page, title: str, png: bytes, rect) -> None:
    page.text(0.07, 0.95, title, 12, bold=True)
    page.image(rect, png)


def _regions_page(page, ctx: dict, hist_png: bytes) -> None:
    _image_page(page, "Histogram", hist_png, [0.05, 0.68, 0.9, 0.25])
    page.text(0.07, 0.63, "Worst regions (clustered out-of-tolerance points)", 12, bold=True)
    if ctx["regions"]:
        u = ctx["unit"]
        head = [
            "#",
            "kind",
            f"centre x ({u})",
            f"centre y ({u})",
            f"centre z ({u})",
            f"size ({u})",
            "points",
            f"max dev ({u})",
            f"mean dev ({u})",
        ]
        rows = [
            [
                f"R{i + 1}",
                r["kind"],
                *(f"{v:.5g}" for v in r["center"]),
                r["size"],
                str(r["n_points"]),
                f"{r['max_deviation']:+.4g}",
                f"{r['mean_deviation']:+.4g}",
            ]
            for i, r in enumerate(ctx["regions"])
        ]
        table(page, 0.07, 0.61, 0.86, [head] + rows, 7.5)
    else:
        page.text(0.07, 0.582, "No out-of-tolerance region.", 9)
    y = 0.28
    if ctx["callouts"]:
        page.text(0.07, y, "Callouts", 12, bold=True)
        for i, c in enumerate(ctx["callouts"][:8]):
            y -= 0.018
            pt = ", ".join(f"{v:.5g}" for v in c["point"])
            page.text(0.07, y, f"{i + 1}. ({pt})  {c['deviation']:+.4g}  {c.get('note', '')}", 8)
    page.text(
        0.07,
        0.08,
        "Inspector: ______________________________      Date: ________________      Signature: ______________________",
        9,
    )


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text
