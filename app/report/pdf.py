"""report.pdf: the HTML report's content laid out on A4 pages: the summary (verdict, specification, every
characteristic), the measurement conditions and alignment, the deviation maps, the histogram with the worst
regions and callouts, the GD&T detail, sections, and the sign-off last. Written directly (:mod:`.pdfdoc`,
standard fonts) when every text is printable ASCII, else by matplotlib (:mod:`.mpldoc`, embedded fonts): the
same layout."""

from __future__ import annotations

from scanqc.app.report.table import table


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
    """Summary first (the characteristics), then the conditions, the maps, the regions, the GD&T detail, the
    sections, and the sign-off last; every page with the running header and its number."""
    import scanqc.app.report.pages as P

    rows = ctx.get("char_rows", [])
    first, rest = rows[: P.CHAR_ROWS], rows[P.CHAR_ROWS :]
    pages = [lambda p: P.summary_page(p, ctx, first)]
    if ctx["inspected"]:
        pages += [
            lambda p, chunk=rest[k : k + 60]: P.more_characteristics(p, ctx, chunk) for k in range(0, len(rest), 60)
        ]
        if ctx.get("char_notes"):
            pages.append(lambda p: _notes_page(p, ctx))
        pages += [
            lambda p: P.conditions_page(p, ctx),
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
        pages.append(lambda p: P.signoff_page(p, ctx))
    for k, draw in enumerate(pages, start=1):
        page = doc.page()
        P.running(page, ctx, k, len(pages))
        draw(page)
    doc.write(path, title=f"ScanQC inspection report: {ctx['part']}", creator=f"ScanQC {ctx['version']}")


def _notes_page(page, ctx: dict) -> None:
    from scanqc.app.report.pages import notes_block

    page.text(0.07, 0.94, "Notes on the characteristics (by row number)", 11, bold=True)
    notes_block(page, ctx["char_notes"], 0.92)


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
            page.text(0.07, y, f"#{c.get('number') or i + 1} ({pt})  {c['deviation']:+.4g}  {c.get('note', '')}", 8)


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text
