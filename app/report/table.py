"""A table drawn on a report page (:mod:`.pdfdoc` or :mod:`.mpldoc`): cells in rows, columns as wide as
their text needs, optional fills."""

from __future__ import annotations

from scanqc.app.report.pdfdoc import text_width

ROW = 12.0 / 841.89  # a table row: 12 points, in page heights
PAGE_W = 595.28  # points


def table(
    page, x: float, top: float, width: float, rows: list[list[str]], size: float, fills: dict | None = None
) -> float:
    """Rows of cells from ``top`` down (each ``ROW`` high), the text centred; columns as wide as
    their longest text needs, spread over ``width`` (page fractions); ``fills``: (row, column) ->
    colour. Returns the table's bottom."""
    ncol = max(len(r) for r in rows)
    need = [max(text_width(r[j], size) if j < len(r) else 0.0 for r in rows) / PAGE_W + 0.012 for j in range(ncol)]
    slack = (width - sum(need)) / ncol
    cols = [n + slack for n in need] if slack >= 0 else [n * width / sum(need) for n in need]
    y = top
    for i, r in enumerate(rows):
        x0 = x
        for j, w in enumerate(cols):
            fill = (fills or {}).get((i, j))
            page.rect(x0, y - ROW, x0 + w, y, fill=fill if fill is not None else (1, 1, 1), edge=(0, 0, 0), lw=0.5)
            if j < len(r) and r[j]:
                page.text(x0 + w / 2, y - ROW + (ROW - 0.72 * size / 841.89) / 2, r[j], size, ha="center")
            x0 += w
        y -= ROW
    return y
