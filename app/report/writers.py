"""Write an inspection's outputs into a folder."""

from __future__ import annotations

import base64
import datetime as _dt
import json
from pathlib import Path

import numpy as np

from scanqc.app.report.maps import histogram_png, views_png
from scanqc.app.report.method import method_rows, method_summary
from scanqc.app.words import VERDICT_WORDS
from scanqc.registration.result import jsonable


def _static_dir() -> Path:
    """static/ in a source checkout, or where a wheel install put it (share/scanqc/static)."""
    import sys

    for d in (Path(__file__).resolve().parents[2] / "static", Path(sys.prefix) / "share" / "scanqc" / "static"):
        if (d / "report.html.j2").exists():
            return d
    raise FileNotFoundError("report template static/report.html.j2 not found (broken install?)")


def summary(result, *, scan_path: str, cad_path: str, files: dict | None = None, fields: dict | None = None) -> dict:
    """The JSON object of an inspection (the CLI's --json output and summary.json); ``fields`` is the
    measurement's identification (part / serial, operator, instrument, drawing revision)."""
    from scanqc.registration import __version__

    out = result.to_dict()
    out.update(
        {
            "scan": str(scan_path),
            "cad": str(cad_path),
            "version": __version__,
            "files": files or {},
            "config": jsonable(result.config.to_dict()),
            "report": dict(fields or {}),
        }
    )
    return jsonable(out)


BLOCK = 1 << 18  # rows formatted or packed at a time: a few MB, reused, where whole-scan buffers were hundreds


def write_csv(path: Path, points: np.ndarray, dev: np.ndarray) -> None:
    """``x,y,z,deviation``, one row per scan point in input order (CAD frame); each column in fixed
    decimals holding 9 significant digits at its largest value (scanqc.registration.io._fixed: compiled,
    ~10 M rows a second, where %-formatting did ~1 M), written in blocks of ``BLOCK`` rows."""
    from concurrent.futures import ThreadPoolExecutor

    from scanqc.registration.io._fixed import RowText, column_decimals, decimals
    from scanqc.registration.io.direct import open_output

    decs = column_decimals(points) + [decimals(dev)]
    with open_output(path, 40 * len(points)) as fh, ThreadPoolExecutor(1, thread_name_prefix="scanqc-csv") as out:
        fh.write(b"x,y,z,deviation\n")  # a block is formatted into one buffer while the one before is written
        block = np.empty((max(1, min(len(points), BLOCK)), 4))
        texts, written = [RowText(decs, len(block)), RowText(decs, len(block))], [None, None]
        for n, s in enumerate(range(0, len(points), len(block))):
            b = block[: min(len(block), len(points) - s)]
            b[:, :3], b[:, 3] = points[s : s + len(b)], dev[s : s + len(b)]
            if written[n % 2] is not None:
                written[n % 2].result()  # that buffer's last block is out (its error, if any, raised here)
            written[n % 2] = out.submit(_write_pieces, fh, texts[n % 2].pieces(b))
        for w in written:
            if w is not None:
                w.result()


def _write_pieces(fh, pieces) -> None:
    for piece in pieces:
        fh.write(piece)


def write_ply(
    path: Path,
    points: np.ndarray,
    dev: np.ndarray,
    uncertain: np.ndarray,
    tol,
    rng=None,
    deformation: np.ndarray | None = None,
) -> None:
    """Binary PLY: x y z, uchar red green blue (the report's colour map), float deviation, uchar
    sign_uncertain, and with ``--flexible`` float deformation (the bending taken out); the records
    packed ``BLOCK`` at a time into one reused buffer. x y z are float where float keeps them within
    a thousandth of the tolerance (:func:`coordinate_type`), double otherwise (large survey frames,
    very tight tolerances); the deviations are float: their relative rounding (6e-8) is far below
    any tolerance. Half the bytes of all-double records (20 a point, not 36) on a part in mm."""
    from scanqc.app.report.figures import color_table
    from scanqc.registration.io._records import pack_records, record_dtype
    from scanqc.registration.io.direct import open_output

    dtype = record_dtype(
        coordinate_type(points, tol) == "<f8",
        "deviation",
        "sign_uncertain",
        [("deformation", "<f4")] if deformation is not None else [],
    )
    kind = {"f4": "float", "f8": "double", "u1": "uchar"}
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment ScanQC deviation map (CAD frame)\n"
        f"element vertex {len(points)}\n"
        + "".join(f"property {kind[dtype[n].str[1:]]} {n}\n" for n in dtype.names)
        + "end_header\n"
    )
    lo, hi, lut, grey = color_table(tol, rng)  # the table deviation_colors_u8 indexes: the same colours
    block = np.empty(min(len(points), BLOCK), dtype=dtype)
    with open_output(path, dtype.itemsize * len(points)) as fh:
        fh.write(header.encode("ascii"))
        for s in range(0, len(points), max(1, len(block))):
            k = slice(s, s + len(block))
            rows = pack_records(points[k], dev[k], uncertain[k], lut, grey, lo, hi, block)
            if deformation is not None:
                rows["deformation"] = deformation[k]
            fh.write(memoryview(rows).cast("B"))  # the records as they are, no copy


def coordinate_type(points: np.ndarray, tol) -> str:
    """``"<f4"`` when float's rounding at the largest coordinate (half a unit in the last place:
    |x| * 2**-24) is at most a thousandth of the tolerance's narrower side, else ``"<f8"``: a 150 mm
    part at +/-0.1 mm is kept to 9e-6 mm in float; a survey frame 5e6 m from its origin needs double."""
    sides = [abs(v) for v in (tol.upper, tol.lower) if v != 0 and np.isfinite(v)]
    if len(points) == 0 or not sides:
        return "<f8"
    big = float(max(np.max(points), -np.min(points)))
    return "<f4" if big * 2.0**-24 <= 1e-3 * min(sides) else "<f8"


def _unit(result) -> str:
    """The length unit every deviation is in (the CAD's), for labels and table headers."""
    return result.units.get("cad_units") or "CAD units"


def _context(result, summ: dict, large_png: bytes, views_png: bytes, hist_png: bytes, callouts) -> dict:
    s = result.stats
    stats_rows = (
        []
        if s is None
        else [
            ("n", f"{s.n}"),
            ("mean", f"{s.mean:+.4g}"),
            ("std", f"{s.std:.4g}"),
            ("RMS", f"{s.rms:.4g}"),
            ("min", f"{s.min:+.4g}"),
            ("max", f"{s.max:+.4g}"),
            ("p05", f"{s.p05:+.4g}"),
            ("p50", f"{s.p50:+.4g}"),
            ("p95", f"{s.p95:+.4g}"),
            ("within %", f"{s.within_tolerance_pct:.2f}"),
            ("above %", f"{s.above_pct:.2f}"),
            ("below %", f"{s.below_pct:.2f}"),
            ("sign uncertain %", f"{s.sign_uncertain_pct:.2f}"),
        ]
    )
    f = result.fit
    rows = method_rows(result)
    if f is not None:
        rows += [("fit RMS", f"{f.rms:.5g}"), ("fit inliers", f"{100 * f.inlier_fraction:.1f}% of {f.n_points} points")]
    units = result.units
    unit_txt = result.units.get("cad_units") or "as in the CAD file (not stated)"
    if units.get("scale_applied", 1.0) != 1.0:
        unit_txt += f"; scan scaled x{units['scale_applied']:g} from {result.config.scan_units}"
    warnings = list(result.mesh_check.messages)
    fields = summ.get("report") or {}
    meta = [
        (label, fields[k])
        for k, label in (
            ("part", "Part / serial"),
            ("operator", "Operator"),
            ("instrument", "Instrument"),
            ("drawing_revision", "Drawing revision"),
            ("cad_repair", "CAD mesh repaired (--repair-cad)"),
        )
        if fields.get(k)
    ]
    return {
        **_summary_keys(result, summ, fields),
        "part": fields.get("part") or Path(summ["cad"]).stem,
        "scan_file": summ["scan"],
        "cad_file": summ["cad"],
        "meta": meta,
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "units": unit_txt,
        "version": summ["version"],
        "unit": _unit(result),
        "inspected": result.ok,
        "verdict_text": VERDICT_WORDS[result.verdict],
        "verdict_class": result.verdict or "failed",
        "reason": result.reason,
        "warnings": warnings,
        "align": {"method": method_summary(result), "rows": rows},
        "T": np.asarray(result.T_cad_scan).tolist(),
        "stats": stats_rows,
        "regions": [dict(r.to_dict(), size=f"{max(r.size):.4g}") for r in result.regions],
        "large_png": base64.b64encode(large_png).decode("ascii"),
        "views_png": base64.b64encode(views_png).decode("ascii"),
        "hist_png": base64.b64encode(hist_png).decode("ascii"),
        "callouts": callouts or [],
    }


def _sections(result, at: dict, unit: str, color_range) -> list[dict]:
    """Each section's CSV written, and its figure for the report (name, PNG as base64 and bytes)."""
    from scanqc.app.report.sections import section_pngs, write_section_csv

    out = []
    for i, (cut, png) in enumerate(
        zip(result.sections, section_pngs(result.sections, result.tolerance, unit=unit, rng=color_range))
    ):
        write_section_csv(at[f"section_{i + 1}"], cut, result.points_cad)
        out.append({"name": cut.plane.name, "png": base64.b64encode(png).decode("ascii"), "png_bytes": png})
    return out


def _bending(result, unit: str) -> dict | None:
    """With ``--flexible``: the four views coloured by the bending taken out (the deformation layer)."""
    f = result.flexible
    if f is None:
        return None
    rng = max(float(np.max(np.abs(f.deformation))), 1e-12)
    png = views_png(result.points_cad, f.deformation, result.tolerance, rng=rng, unit=unit)
    name = (
        f"Bending taken out (--flexible): up to {f.max_abs:.4g} {unit}, RMS {f.rms:.4g}, stiffness length "
        f"{f.stiffness_length:.4g}; the deviation maps are after it"
    )
    return {"name": name, "png": base64.b64encode(png).decode("ascii"), "png_bytes": png}


def _summary_keys(result, summ: dict, fields: dict) -> dict:
    """The summary page's parts: the specification, the characteristics table and its notes, the conditions,
    the pose in words (:mod:`.summary`)."""
    import scanqc.app.report.summary as S

    unit = _unit(result)
    rule = result.part.decision_rule if getattr(result, "part", None) is not None else result.config.decision_rule
    rows, notes = S.characteristic_rows(result, summ) if result.ok else ([], [])
    instrument = fields.get("instrument") or "the scanner (not stated)"
    conditions = [
        ("Instrument", instrument),
        ("Operator", fields.get("operator") or "not stated"),
        ("Date", _dt.datetime.now().strftime("%Y-%m-%d %H:%M")),
        ("Software", f"ScanQC {summ['version']}"),
        ("Decision rule", S.RULE_WORDS.get(rule, rule)),
        ("Units", unit),
        ("Scan points", f"{result.stats.n:,}" if result.stats is not None else "-"),
    ]
    return {
        "spec": S.specification(result, unit) if result.ok else [],
        "char_head": S.CHAR_HEAD,
        "char_rows": rows,
        "char_notes": notes,
        "conditions": conditions,
        "pose_words": S.pose_words(result, unit) if result.ok else [],
        "rule_words": S.RULE_WORDS.get(rule, rule),
        "instrument": instrument,
    }


def write_html(path: Path, ctx: dict) -> None:
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(_static_dir())), autoescape=True)
    path.write_text(env.get_template("report.html.j2").render(**ctx), encoding="utf-8")


def write_all(
    result,
    out_dir,
    *,
    scan_path: str,
    cad_path: str,
    cad_mesh=None,
    callouts=None,
    color_range=None,
    fields: dict | None = None,
    csv: bool = True,
) -> dict:
    """Write every output (deviations.csv only with ``csv``; all or nothing: see :func:`scanqc.app.outputs.staged`);
    returns the summary dict (with ``files``, their final paths). A failed inspection gets summary.json and a "not
    inspected"
    report only: no deviations, map, statistics or sign-off (its numbers mean nothing)."""
    from scanqc.app.outputs import staged

    out = Path(out_dir)
    names = (("summary", "summary.json"), ("html", "report.html"), ("pdf", "report.pdf"))
    if result.ok:
        names = (("csv", "deviations.csv"),) * csv + (("ply", "deviation.ply"),) + names
        if result.part is not None:
            names = (("features_csv", "features.csv"),) + names
        names = tuple((f"section_{i + 1}", f"section_{i + 1}.csv") for i in range(len(result.sections))) + names
    with staged(out) as tmp:
        return _write_all(
            result,
            {k: str(out / v) for k, v in names},
            {k: tmp / v for k, v in names},
            scan_path=scan_path,
            cad_path=cad_path,
            cad_mesh=cad_mesh,
            callouts=callouts,
            color_range=color_range,
            fields=fields,
        )


def _write_all(result, files: dict, at: dict, *, scan_path, cad_path, cad_mesh, callouts, color_range, fields) -> dict:
    summ = summary(result, scan_path=scan_path, cad_path=cad_path, files=files, fields=fields)
    if not result.ok:
        ctx = _context(result, summ, b"", b"", b"", [])
        write_html(at["html"], ctx)
        from scanqc.app.report.pdf import write_pdf

        write_pdf(at["pdf"], ctx, b"", b"", b"")
        at["summary"].write_text(json.dumps(summ, indent=1, allow_nan=False))
        return summ
    from concurrent.futures import ThreadPoolExecutor

    # the bulk writers use numpy and compiled kernels only; matplotlib (the sections' figures) imports on this thread
    with ThreadPoolExecutor(2, thread_name_prefix="scanqc-bulk") as pool:  # the big files beside the figures
        bulk = [pool.submit(_write_ply, result, at, color_range)]
        if "csv" in at:
            bulk.append(pool.submit(write_csv, at["csv"], result.points_cad, result.deviations))
        summ = _write_reports(result, summ, at, cad_mesh=cad_mesh, callouts=callouts, color_range=color_range)
        for b in bulk:
            b.result()  # its error, if any, is the job's
    return summ


def _write_ply(result, at: dict, color_range) -> None:
    """deviation.ply, written (numpy and I/O: the GIL mostly released) while the figures draw, beside
    deviations.csv (compiled)."""
    write_ply(
        at["ply"],
        result.points_cad,
        result.deviations,
        result.sign_uncertain,
        result.tolerance,
        color_range,
        deformation=None if result.flexible is None else result.flexible.deformation,
    )


def _write_reports(result, summ: dict, at: dict, *, cad_mesh, callouts, color_range) -> dict:
    """The figures, report.html, report.pdf, features.csv, sections and summary.json of an inspection."""
    cad_pts = None
    if cad_mesh is not None:
        cad_pts = cad_mesh.sample_points(float(np.sqrt(cad_mesh.area / 30000)), seed=0, max_points=30000).points
    unit = _unit(result)
    from scanqc.app.report.gdt import view_labels
    from scanqc.app.report.summary import flags

    labels = (
        view_labels(result)
        + flags(result)  # each characteristic's row number on its feature
        + [(f"R{i + 1}", r.center) for i, r in enumerate(result.regions)]
        + [(f"#{c.get('number') or i + 1}", c["point"]) for i, c in enumerate(callouts or [])]
    )
    views = views_png(
        result.points_cad,
        result.deviations,
        result.tolerance,
        cad_points=cad_pts,
        rng=color_range,
        spacing=result.scan_spacing,
        labels=labels,
        unit=unit,
    )
    large = views_png(
        result.points_cad,
        result.deviations,
        result.tolerance,
        cad_points=cad_pts,
        rng=color_range,
        spacing=result.scan_spacing,
        labels=labels,
        unit=unit,
        only="isometric",
        max_points=400_000,
    )
    hist = histogram_png(result.deviations, result.tolerance, rng=color_range, unit=unit, stats=result.stats)
    ctx = _context(result, summ, large, views, hist, callouts)
    from scanqc.app.report.gdt import tables, write_features_csv

    ctx.update(tables(summ))
    if "features_csv" in at:
        write_features_csv(at["features_csv"], summ)
    ctx["sections"] = _sections(result, at, unit, color_range)
    ctx["bending"] = _bending(result, unit)
    write_html(at["html"], ctx)
    from scanqc.app.report.pdf import write_pdf

    write_pdf(at["pdf"], ctx, large, views, hist)
    at["summary"].write_text(json.dumps(summ, indent=1, allow_nan=False))
    return summ
