"""Write an inspection's outputs into a folder."""

from __future__ import annotations

import base64
import datetime as _dt
import json
from pathlib import Path

import numpy as np

from registration.result import jsonable

from .figures import deviation_colors, figure_png, histogram_figure, views_figure

def _static_dir() -> Path:
    """static/ in a source checkout, or where a wheel install put it (share/scanqc/static)."""
    import sys

    for d in (Path(__file__).resolve().parents[2] / "static", Path(sys.prefix) / "share" / "scanqc" / "static"):
        if (d / "report.html.j2").exists():
            return d
    raise FileNotFoundError("report template static/report.html.j2 not found (broken install?)")


def summary(result, *, scan_path: str, cad_path: str, files: dict | None = None) -> dict:
    """The JSON object of an inspection (the CLI's --json output and summary.json)."""
    from registration import __version__

    out = result.to_dict()
    out.update({
        "scan": str(scan_path), "cad": str(cad_path), "version": __version__, "files": files or {},
        "config": jsonable(result.config.to_dict()),
    })
    return jsonable(out)


def write_csv(path: Path, points: np.ndarray, dev: np.ndarray) -> None:
    """``x,y,z,deviation``, one row per scan point in input order (CAD frame)."""
    data = np.column_stack([points, dev])
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write("x,y,z,deviation\n")
        for s in range(0, len(data), 100_000):  # one format string per block: ~4x faster than np.savetxt
            blk = data[s : s + 100_000]
            fh.write(("%.9g,%.9g,%.9g,%.9g\n" * len(blk)) % tuple(blk.ravel().tolist()))


def write_ply(path: Path, points: np.ndarray, dev: np.ndarray, uncertain: np.ndarray, tol, rng=None) -> None:
    """Binary PLY: double x y z, uchar red green blue (the report's colour map), double deviation,
    uchar sign_uncertain."""
    rgb = np.round(deviation_colors(dev, tol, rng) * 255).astype(np.uint8)
    dt = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                   ("deviation", "<f8"), ("sign_uncertain", "u1")])
    arr = np.empty(len(points), dtype=dt)
    arr["x"], arr["y"], arr["z"] = points.T
    arr["red"], arr["green"], arr["blue"] = rgb.T
    arr["deviation"] = dev
    arr["sign_uncertain"] = uncertain.astype(np.uint8)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment ScanQC deviation map (CAD frame)\n"
        f"element vertex {len(points)}\nproperty double x\nproperty double y\nproperty double z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty double deviation\n"
        "property uchar sign_uncertain\nend_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(arr.tobytes())


def _context(result, summ: dict, views_png: bytes, hist_png: bytes, callouts) -> dict:
    s = result.stats
    stats_rows = [] if s is None else [
        ("n", f"{s.n}"), ("mean", f"{s.mean:+.4g}"), ("std", f"{s.std:.4g}"), ("RMS", f"{s.rms:.4g}"),
        ("min", f"{s.min:+.4g}"), ("max", f"{s.max:+.4g}"), ("p05", f"{s.p05:+.4g}"), ("p50", f"{s.p50:+.4g}"),
        ("p95", f"{s.p95:+.4g}"), ("within %", f"{s.within_tolerance_pct:.2f}"), ("above %", f"{s.above_pct:.2f}"),
        ("below %", f"{s.below_pct:.2f}"), ("sign uncertain %", f"{s.sign_uncertain_pct:.2f}"),
    ]
    a, f = result.alignment, result.fit
    rows = []
    if a is not None:
        rows += [("global alignment", f"{a.status} (fitness {a.fitness:.3f}, overlap {a.overlap:.3f}, voxel {a.voxel_size:.4g})")]
    else:
        rows += [("global alignment", "skipped (initial transform given)")]
    if f is not None:
        rows += [("surface fit", f"{f.iterations} iterations, {f.reason}; Tukey scale {f.kernel_scale:.4g}"),
                 ("fit RMS", f"{f.rms:.5g}"), ("fit inliers", f"{100 * f.inlier_fraction:.1f}% of {f.n_points} points")]
    units = result.units
    unit_txt = result.units.get("cad_units") or "as in the CAD file (not stated)"
    if units.get("scale_applied", 1.0) != 1.0:
        unit_txt += f"; scan scaled x{units['scale_applied']:g} from {result.config.scan_units}"
    verdict = result.verdict or "no verdict"
    warnings = list(result.mesh_check.messages)
    return {
        "part": Path(summ["cad"]).stem, "scan_file": summ["scan"], "cad_file": summ["cad"],
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"), "units": unit_txt, "version": summ["version"],
        "verdict_text": verdict.upper(), "verdict_class": result.verdict or "failed", "reason": result.reason,
        "warnings": warnings, "align": {"method": "FPFH + RANSAC, multi-scale ICP, robust point-to-plane fit to the CAD triangles", "rows": rows},
        "T": np.asarray(result.T_cad_scan).tolist(), "stats": stats_rows,
        "regions": [dict(r.to_dict(), size=f"{max(r.size):.4g}") for r in result.regions],
        "views_png": base64.b64encode(views_png).decode("ascii"), "hist_png": base64.b64encode(hist_png).decode("ascii"),
        "callouts": callouts or [],
    }


def write_html(path: Path, ctx: dict) -> None:
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(_static_dir())), autoescape=True)
    path.write_text(env.get_template("report.html.j2").render(**ctx), encoding="utf-8")


def write_pdf(path: Path, ctx: dict, views_png: bytes, hist_png: bytes) -> None:
    """The same content as the HTML, laid out on A4 pages with matplotlib."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    A4 = (8.27, 11.69)
    with PdfPages(path, metadata={"Title": f"ScanQC inspection report: {ctx['part']}", "Creator": f"ScanQC {ctx['version']}"}) as pdf:
        fig = plt.figure(figsize=A4)
        y = 0.95
        fig.text(0.07, y, f"Inspection report: {ctx['part']}", fontsize=17, weight="bold")
        y -= 0.035
        for k in ("scan_file", "cad_file", "date", "units"):
            fig.text(0.07, y, f"{k.replace('_file', '').capitalize()}: {ctx[k]}", fontsize=8.5)
            y -= 0.019
        fig.text(0.07, y, f"Software: ScanQC {ctx['version']}", fontsize=8.5)
        y -= 0.05
        color = {"pass": "#1a8f3c", "fail": "#c62828"}.get(ctx["verdict_class"], "#6d6d6d")
        fig.text(0.07, y, f" {ctx['verdict_text']} ", fontsize=20, weight="bold", color="white",
                 bbox={"facecolor": color, "edgecolor": "none", "pad": 6})
        y -= 0.035
        fig.text(0.07, y, _wrap(ctx["reason"], 105), fontsize=8.5, va="top")
        y -= 0.05
        for w in ctx["warnings"]:
            fig.text(0.07, y, _wrap("! " + w, 105), fontsize=8, color="#b35900", va="top")
            y -= 0.03
        y -= 0.01
        fig.text(0.07, y, "Alignment", fontsize=12, weight="bold")
        y -= 0.022
        fig.text(0.07, y, ctx["align"]["method"], fontsize=8.5)
        for k, v in ctx["align"]["rows"]:
            y -= 0.018
            fig.text(0.07, y, f"{k}: {v}", fontsize=8.5)
        y -= 0.03
        fig.text(0.07, y, "T_cad_scan:", fontsize=8.5)
        for row in ctx["T"]:
            y -= 0.017
            fig.text(0.1, y, "   ".join(f"{v:+.8f}" for v in row), fontsize=8, family="monospace")
        y -= 0.05
        fig.text(0.07, y, "Statistics", fontsize=12, weight="bold")
        ax = fig.add_axes([0.07, y - 0.12, 0.86, 0.1])
        ax.axis("off")
        if ctx["stats"]:
            half = (len(ctx["stats"]) + 1) // 2
            cells = [[k for k, _ in ctx["stats"][:half]], [v for _, v in ctx["stats"][:half]],
                     [k for k, _ in ctx["stats"][half:]] + [""] * (2 * half - len(ctx["stats"])),
                     [v for _, v in ctx["stats"][half:]] + [""] * (2 * half - len(ctx["stats"]))]
            t = ax.table(cellText=cells, loc="upper left", cellLoc="center")
            t.auto_set_font_size(False)
            t.set_fontsize(8)
            for (r, _), cell in t.get_celld().items():
                if r in (0, 2):
                    cell.set_facecolor("#eeeeee")
        pdf.savefig(fig)
        plt.close(fig)

        def image_page(title, png, rect):
            fig = plt.figure(figsize=A4)
            fig.text(0.07, 0.95, title, fontsize=12, weight="bold")
            ax = fig.add_axes(rect)
            ax.imshow(mpimg.imread(io.BytesIO(png), format="png"))
            ax.axis("off")
            return fig

        fig = image_page("Deviation map", views_png, [0.05, 0.2, 0.9, 0.72])
        pdf.savefig(fig)
        plt.close(fig)

        fig = image_page("Histogram", hist_png, [0.05, 0.68, 0.9, 0.25])
        fig.text(0.07, 0.63, "Worst regions (clustered out-of-tolerance points)", fontsize=12, weight="bold")
        ax = fig.add_axes([0.07, 0.33, 0.86, 0.28])
        ax.axis("off")
        if ctx["regions"]:
            head = ["#", "kind", "centre x", "centre y", "centre z", "size", "points", "max dev", "mean dev"]
            rows = [[str(i + 1), r["kind"], *(f"{v:.5g}" for v in r["center"]), r["size"], str(r["n_points"]),
                     f"{r['max_deviation']:+.4g}", f"{r['mean_deviation']:+.4g}"] for i, r in enumerate(ctx["regions"])]
            t = ax.table(cellText=rows, colLabels=head, loc="upper left", cellLoc="center")
            t.auto_set_font_size(False)
            t.set_fontsize(7.5)
        else:
            ax.text(0, 0.9, "No out-of-tolerance region.", fontsize=9)
        y = 0.28
        if ctx["callouts"]:
            fig.text(0.07, y, "Callouts", fontsize=12, weight="bold")
            for i, c in enumerate(ctx["callouts"][:8]):
                y -= 0.018
                fig.text(0.07, y, f"{i + 1}. ({', '.join(f'{v:.5g}' for v in c['point'])})  {c['deviation']:+.4g}  {c.get('note', '')}", fontsize=8)
        fig.text(0.07, 0.08, "Inspector: ______________________________      Date: ________________      Signature: ______________________", fontsize=9)
        pdf.savefig(fig)
        plt.close(fig)


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text


def write_all(result, out_dir, *, scan_path: str, cad_path: str, cad_mesh=None, callouts=None, color_range=None) -> dict:
    """Write every output; returns the summary dict (with ``files``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {k: str(out / v) for k, v in (("csv", "deviations.csv"), ("ply", "deviation.ply"), ("summary", "summary.json"),
                                          ("html", "report.html"), ("pdf", "report.pdf"))}
    write_csv(Path(files["csv"]), result.points_cad, result.deviations)
    write_ply(Path(files["ply"]), result.points_cad, result.deviations, result.sign_uncertain, result.tolerance, color_range)
    cad_pts = None
    if cad_mesh is not None:
        cad_pts = cad_mesh.sample_points(float(np.sqrt(cad_mesh.area / 30000)), seed=0, max_points=30000).points
    views = figure_png(views_figure(result.points_cad, result.deviations, result.tolerance, cad_points=cad_pts, rng=color_range))
    hist = figure_png(histogram_figure(result.deviations, result.tolerance, rng=color_range))
    summ = summary(result, scan_path=scan_path, cad_path=cad_path, files=files)
    ctx = _context(result, summ, views, hist, callouts)
    write_html(Path(files["html"]), ctx)
    write_pdf(Path(files["pdf"]), ctx, views, hist)
    Path(files["summary"]).write_text(json.dumps(summ, indent=1, allow_nan=False))
    return summ
