"""The PDF report's own pages: the summary first (identification, verdict, specification, every
characteristic in one table), the measurement conditions and the pose in words, the sign-off last; and the
running header and page numbers every page carries. Drawn on :mod:`.pdfdoc` or :mod:`.mpldoc` pages."""

from __future__ import annotations

import textwrap

from scanqc.app.report.table import table

VERDICT_FILL = {"FAIL": (0.957, 0.714, 0.714), "PASS": (0.784, 0.925, 0.784), "NOT PROVEN": (0.969, 0.89, 0.631)}
CHAR_ROWS = 30  # characteristic rows on the summary page; more continue on the pages after it


def wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


def running(page, ctx: dict, k: int, n: int) -> None:
    """The header (part, serial, date) and the footer (page k of n) of every page."""
    serial = dict(ctx["meta"]).get("Part / serial", "")
    head = f"ScanQC inspection report | {ctx['part']}" + (f" | {serial}" if serial and serial != ctx["part"] else "")
    page.text(0.07, 0.975, f"{head} | {ctx['date']}", 7, color=(0.35, 0.35, 0.35))
    page.text(0.93, 0.02, f"page {k} of {n}", 7, color=(0.35, 0.35, 0.35), ha="right")
    page.text(0.07, 0.02, f"ScanQC {ctx['version']}", 7, color=(0.35, 0.35, 0.35))


def _rows_table(page, top: float, head: list[str], rows: list[list[str]]) -> float:
    cells = [[(v if len(v) <= 58 else v[:56] + "..") for v in r] for r in rows]
    j = head.index("verdict")
    fills = {(i + 1, j): VERDICT_FILL.get(r[j], (0.933, 0.933, 0.933)) for i, r in enumerate(cells)}
    fills |= {(0, c): (0.9, 0.9, 0.9) for c in range(len(head))}
    return table(page, 0.05, top, 0.9, [head] + cells, 6.5, fills)


def summary_page(page, ctx: dict, rows: list[list[str]]) -> None:
    """Page 1: who and what, the verdict, what it was judged against, and the characteristics table."""
    y = 0.94
    page.text(0.07, y, f"Inspection report: {ctx['part']}", 16, bold=True)
    y -= 0.03
    ident = [("Scan file", ctx["scan_file"]), ("CAD file", ctx["cad_file"]), ("Date", ctx["date"])] + ctx["meta"]
    for k, v in ident:
        page.text(0.07, y, f"{k}: {v}", 8)
        y -= 0.016
    y -= 0.025
    color = {"pass": (0.102, 0.561, 0.235), "fail": (0.776, 0.157, 0.157)}.get(ctx["verdict_class"], (0.43,) * 3)
    page.label(0.07, y, ctx["verdict_text"], 18, color=(1, 1, 1), fill=color, pad=6)
    y -= 0.03
    reason = wrap(ctx["reason"], 110)
    page.text(0.07, y, reason, 7.5, va="top")
    y -= 0.03 + 0.011 * reason.count("\n")
    if not ctx["inspected"]:
        msg = (
            "The scan could not be fitted to the CAD with confidence, so there are no deviations, statistics or "
            "characteristics to report, and nothing to sign."
        )
        page.text(0.07, y, wrap(msg, 105), 9, va="top")
        return
    page.text(0.07, y, "Specification", 11, bold=True)
    for line in ctx["spec"]:
        text = wrap(line, 115)
        y -= 0.017
        page.text(0.07, y, text, 7.5, va="top")
        y -= 0.011 * text.count("\n")
    y -= 0.035
    page.text(0.07, y, f"Characteristics ({ctx['unit']})", 11, bold=True)
    _rows_table(page, y - 0.01, ctx["char_head"], rows)


def more_characteristics(page, ctx: dict, rows: list[list[str]]) -> None:
    page.text(0.07, 0.94, f"Characteristics, continued ({ctx['unit']})", 11, bold=True)
    _rows_table(page, 0.93, ctx["char_head"], rows)


def notes_block(page, notes: list[str], top: float) -> None:
    y = top
    for n in notes:
        text = wrap(n, 120)
        page.text(0.07, y, text, 6.5, va="top")
        y -= 0.011 * (text.count("\n") + 1) + 0.003


def conditions_page(page, ctx: dict) -> None:
    """The measurement conditions, the alignment in words (and its matrix), the statistics."""
    y = 0.94
    page.text(0.07, y, "Measurement conditions", 12, bold=True)
    for k, v in ctx["conditions"]:
        y -= 0.018
        page.text(0.07, y, f"{k}: {v}", 8)
    y -= 0.04
    page.text(0.07, y, "Alignment", 12, bold=True)
    y -= 0.022
    for line in [ctx["align"]["method"], *ctx["pose_words"]] + [f"{k}: {v}" for k, v in ctx["align"]["rows"]]:
        text = wrap(line, 115)
        page.text(0.07, y, text, 7.5, va="top")
        y -= 0.014 * (text.count("\n") + 1) + 0.004
    y -= 0.012
    page.text(0.07, y, "T_cad_scan (maps scan points into the CAD frame):", 7.5)
    for row in ctx["T"]:
        y -= 0.015
        page.text(0.1, y, "   ".join(f"{v:+.8f}" for v in row), 7.5, mono=True)
    y -= 0.05
    page.text(0.07, y, f"Statistics ({ctx['unit']}; percentages of all points)", 12, bold=True)
    if ctx["stats"]:
        half = (len(ctx["stats"]) + 1) // 2
        s = ctx["stats"]
        pad = [""] * (2 * half - len(s))
        cells = [[k for k, _ in s[:half]], [v for _, v in s[:half]], [k for k, _ in s[half:]] + pad]
        cells.append([v for _, v in s[half:]] + pad)
        grey = (0.933, 0.933, 0.933)
        table(page, 0.07, y - 0.02, 0.86, cells, 8, {(r, c): grey for r in (0, 2) for c in range(half)})


def signoff_page(page, ctx: dict) -> None:
    """The last page: the decision as it will be signed, the rule it was made by, and the signatures."""
    page.text(0.07, 0.94, "Sign-off", 14, bold=True)
    text = wrap(
        f"Part {ctx['part']}: {ctx['verdict_text']} against the specification on page 1, decided by "
        f"{ctx['rule_words']}. Measured with {ctx['instrument']}; evaluated by ScanQC {ctx['version']}.",
        105,
    )
    page.text(0.07, 0.91, text, 9, va="top")
    y = 0.8
    for who in ("Inspector", "Approved by"):
        page.text(0.07, y, f"{who}: ______________________________", 10)
        page.text(0.52, y, "Date: ______________", 10)
        page.text(0.72, y, "Signature: ______________", 10)
        y -= 0.07
