"""The report's first page as an inspector expects it: the specification the part was judged against (with its
unit), one table of every characteristic (nominal, actual, deviation, tolerance, share of tolerance used,
verdict), the measurement conditions, and the pose in words and in datum terms; the numbered flags that put each
characteristic on the map. Plain data for the HTML and the PDF alike."""

from __future__ import annotations

import numpy as np

import scanqc.app.report.names as names

RULE_WORDS = {
    "simple": "simple acceptance: a value inside its limits passes",
    "iso14253": "ISO 14253-1: conformance proven only with the expanded uncertainty (k=2) inside the limits",
}
CHAR_HEAD = ["#", "characteristic", "nominal", "actual", "deviation", "tolerance", "% of tol.", "verdict"]


def specification(result, unit: str) -> list[str]:
    """What the part was judged against, as a drawing or a plan states it."""
    t, cfg = result.tolerance, result.config
    lines = [
        f"Surface of the whole part: deviation from the CAD within [{t.lower:+g}, {t.upper:+g}] {unit} on at least "
        f"{result.pass_pct:g}% of the scan points"
    ]
    if cfg.max_excursion is not None:
        size = f" over a region larger than {cfg.excursion_size:g} {unit}" if cfg.excursion_size else ""
        lines.append(f"and no deviation beyond {cfg.max_excursion:g} times the band{size}")
    part = getattr(result, "part", None)
    if part is not None and (part.gdt or part.dimensions):
        lines.append(
            f"the drawing's {len(part.gdt)} GD&T characteristics and {len(part.dimensions)} toleranced sizes "
            f"(the STEP file's PMI), decided by {RULE_WORDS.get(part.decision_rule, part.decision_rule)}"
        )
    return lines


def _f(v, fmt: str = "%.4f") -> str:
    return "-" if v is None else fmt % v


def _pct(v) -> str:
    return "-" if v is None else ("past limit" if v == float("inf") else f"{v:.0f}%")


def characteristic_rows(result, summ: dict) -> tuple[list[list[str]], list[str]]:
    """(rows of :data:`CHAR_HEAD`, notes numbered as the rows that carry them): the whole surface first, then
    each GD&T item by its frame, then each toleranced size."""
    s, t = result.stats, result.tolerance
    worst = max(s.max / t.upper if t.upper > 0 else 0.0, s.min / t.lower if t.lower < 0 else 0.0)
    held = s.within_tolerance_pct >= result.pass_pct and not any(p.code == "excursion_limit" for p in result.notes)
    rows = [
        [
            "1",
            "surface deviation (share of points within the band)",
            f">= {result.pass_pct:g}%",
            f"{s.within_tolerance_pct:.2f}%",
            f"max {s.max:+.4f}, min {s.min:+.4f}",
            f"{t.lower:+g} / {t.upper:+g}",
            f"{100 * worst:.0f}% (worst point)",
            "PASS" if held else "FAIL",  # the surface's own rule; the drawing's items have their rows
        ]
    ]
    notes = []
    named = names.feature_names(summ)
    for g in summ.get("gdt", []):
        k = str(len(rows) + 1)
        tol = g.get("tolerance_applied", g["tolerance"])
        on = "; ".join(named.get(i, i) for i in g["features"][:2]) + ("; ..." if len(g["features"]) > 2 else "")
        rows.append(
            [
                k,
                f"{g['name']} | {names.frame_ascii(g, kind=False)}",
                "0",
                _f(g["measured"]),
                _f(g["measured"]),
                _f(tol) + (" (with bonus)" if tol != g["tolerance"] else ""),
                _pct(names.tolerance_used(g)),
                g["verdict"].upper(),
            ]
        )
        notes += [f"({k}) on {on}" + (f"; {g['reason']}" if g.get("reason") else "")]
    for d in summ.get("dimensions", []):
        k = str(len(rows) + 1)
        dev = None if d["measured"] is None else d["measured"] - d["nominal"]
        tol = "-" if d["lower"] is None else f"+{d['upper']:.4g} / -{d['lower']:.4g}"
        rows.append(
            [
                k,
                d["name"] + (f" ({d['method']})" if d.get("method") else ""),
                _f(d["nominal"]),
                _f(d["measured"]),
                _f(dev, "%+.4f"),
                tol,
                _pct(names.size_used(d)),
                d["verdict"].upper(),
            ]
        )
        on = "; ".join(named.get(i, i) for i in d["features"])
        notes += [f"({k}) " + "; ".join(x for x in (f"on {on}" if on else "", d.get("reason", "")) if x)]
    return rows, [names.ascii_text(n) for n in notes if not n.endswith(") ")]


def flags(result) -> list[tuple[str, object]]:
    """(text, CAD point): each drawing characteristic's row number at its first feature's scan points, the
    numbers of one feature's characteristics together ("(4) (9)")."""
    part = getattr(result, "part", None)
    if part is None or not result.ok:
        return []
    by_id = {f.id: f for f in part.features}
    at: dict[str, list[str]] = {}
    for k, g in enumerate((*part.gdt, *part.dimensions), start=2):
        f = next((by_id[i] for i in g.features if i in by_id and len(by_id[i].points)), None)
        if f is not None:
            at.setdefault(f.id, []).append(f"({k})")
    return [(" ".join(v), np.asarray(result.points_cad[by_id[i].points].mean(0))) for i, v in at.items()]


def pose_words(result, unit: str) -> list[str]:
    """The pose found, said as a turn and a shift (not only its matrix), and how it stands to the drawing's
    datums when they could be set up on the scan."""
    T = np.asarray(result.T_cad_scan, float)
    R, t = T[:3, :3], T[:3, 3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    axis = w / np.linalg.norm(w) if np.linalg.norm(w) > 1e-12 else np.array([0.0, 0.0, 1.0])
    out = [
        f"the scan was turned {angle:.3f} degrees about ({axis[0]:+.3f}, {axis[1]:+.3f}, {axis[2]:+.3f}) and "
        f"moved ({t[0]:+.4f}, {t[1]:+.4f}, {t[2]:+.4f}) {unit} onto the CAD"
    ]
    part = getattr(result, "part", None)
    fr = part.datum_frame if part is not None else None
    if fr is not None and fr.T is not None:
        D = np.asarray(fr.T, float)
        turn = float(np.degrees(np.arccos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1.0, 1.0))))
        shift = float(np.linalg.norm(D[:3, 3]))
        free = f" (free: {', '.join(fr.free)})" if fr.free else ""
        out.append(
            f"in datum terms: the datums {'|'.join(fr.datums)} simulated on the scan lie {shift:.4f} {unit} and "
            f"{turn:.4f} degrees from the best fit{free}"
        )
    return out
