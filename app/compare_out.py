"""The comparison job every front end runs (:func:`compare_files`) and the files it writes into one folder:
compare.ply, compare.csv, summary.json, report.html and report.pdf (all or nothing)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from scanqc.app.requests import CompareRequest

Progress = Callable[[str, float, str], None]
CSV_BLOCK = 1 << 17
M3C2_COLUMNS = ("distance", "lod", "significant", "n1", "n2", "s1", "s2")


def _quiet(stage: str, fraction: float, message: str) -> None:
    pass


def load_epoch(path, *, name: str | None = None, want_mesh: bool = False):
    """An epoch: a mesh where one is read and wanted (C2M's reference), else a cloud (a mesh's vertices)."""
    from scanqc.registration import Mesh, PointCloud, load

    g = load(path)
    if isinstance(g, Mesh) and not want_mesh:
        return PointCloud(g.vertices, None, None, name or str(path))
    return g


def compare_files(
    req: CompareRequest,
    reference,
    compared,
    *,
    out: Path | None = None,
    core_points=None,
    reference_name: str | None = None,
    compared_name: str | None = None,
    on_progress: Progress = _quiet,
) -> tuple[object, dict]:
    """Compare COMPARED with REFERENCE (files); with ``out`` every output is written there. (result, summary)."""
    from scanqc.app.outputs import display_name, writable_dir
    from scanqc.registration import InputError, Mesh, __version__, load_points
    from scanqc.registration.inspection.compare import compare

    if out is not None:
        writable_dir(out, create=False)
    on_progress("read", 0.01, "reading the epochs")
    ref = load_epoch(reference, name=reference_name, want_mesh=req.method == "c2m")
    if req.method == "c2m" and not isinstance(ref, Mesh):
        raise InputError("c2m needs a mesh as the reference (an STL, OBJ, PLY mesh or STEP part)", path=str(reference))
    cmp_ = load_epoch(compared, name=compared_name)
    core = None if core_points is None else load_points(core_points).points
    result = compare(ref, cmp_, config=req.to_config(), core_points=core, seed=req.seed, on_progress=on_progress)
    summ = result.to_dict()
    summ.update(
        {
            "reference": display_name(reference_name or reference),
            "compared": display_name(compared_name or compared),
            "request": req.model_dump(),
            "version": __version__,
            "files": {},
        }
    )
    if out is not None:
        on_progress("write", 0.95, f"writing {out}")
        summ["files"] = write_comparison(result, summ, Path(out))
    return result, _jsonable(summ)


def _jsonable(obj):
    from scanqc.registration.result import jsonable

    return jsonable(obj)


def write_comparison(result, summ: dict, out: Path) -> dict:
    """compare.ply, compare.csv, report.html, report.pdf and summary.json into ``out`` (staged: all or
    nothing); a failed comparison gets its summary and the report saying why, no distances."""
    from scanqc.app.outputs import staged
    from scanqc.app.report.compare import write_reports

    files: dict[str, str] = {}
    with staged(out) as tmp:
        if result.ok:
            write_ply(tmp / "compare.ply", result)
            write_csv(tmp / "compare.csv", result)
            files.update({"ply": str(out / "compare.ply"), "csv": str(out / "compare.csv")})
        write_reports(result, summ, tmp)
        files.update({"html": str(out / "report.html"), "pdf": str(out / "report.pdf")})
        files["summary"] = str(out / "summary.json")
        summ["files"] = files
        (tmp / "summary.json").write_text(json.dumps(_jsonable(summ), indent=1, allow_nan=False) + "\n")
    return files


def _columns(result) -> tuple[list[str], list[np.ndarray]]:
    names, cols = ["x", "y", "z"], [result.points[:, 0], result.points[:, 1], result.points[:, 2]]
    if result.method == "m3c2":
        for k in M3C2_COLUMNS:
            names.append(k)
            cols.append(getattr(result, k))
    else:
        names.append("distance")
        cols.append(result.distance)
    return names, cols


def write_csv(path: Path, result) -> None:
    """A header line, then one row per compared point (C2C, C2M) or core point (M3C2), ``nan`` where none;
    each column in fixed decimals holding 9 significant digits at its largest value (the inspection's
    compiled writer: ~10 M rows a second where %-formatting did ~1 M)."""
    from scanqc.registration.io._fixed import RowText, column_decimals

    names, cols = _columns(result)
    X = np.empty((min(len(result.points), CSV_BLOCK), len(cols)))
    decs = [column_decimals(np.asarray(c, dtype=np.float64)[:, None], nan=True)[0] for c in cols]
    text = RowText(decs, len(X), nan=True)
    with open(path, "wb") as fh:
        fh.write((",".join(names) + "\n").encode())
        for s in range(0, len(result.points), CSV_BLOCK):
            b = X[: min(CSV_BLOCK, len(result.points) - s)]
            for k, c in enumerate(cols):
                b[:, k] = c[s : s + len(b)]
            for piece in text.pieces(b):
                fh.write(piece)


def write_ply(path: Path, result) -> None:
    """Binary PLY: x y z (double), the distance map's colours, float distance, and for M3C2 float lod, uchar
    significant, int n1 n2, float s1 s2 and float nx ny nz (the normal each distance is along)."""
    from scanqc.app.report.compare import distance_colors

    m3c2 = result.method == "m3c2"
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    fields.append(("distance", "<f4"))
    if m3c2:
        fields += [("lod", "<f4"), ("significant", "u1"), ("n1", "<i4"), ("n2", "<i4"), ("s1", "<f4"), ("s2", "<f4")]
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    rec = np.empty(len(result.points), dtype=np.dtype(fields))
    rec["x"], rec["y"], rec["z"] = result.points.T
    rgb = distance_colors(result)
    rec["red"], rec["green"], rec["blue"] = rgb.T
    rec["distance"] = result.distance
    if m3c2:
        for k in ("lod", "significant", "n1", "n2", "s1", "s2"):
            rec[k] = getattr(result, k)
        rec["nx"], rec["ny"], rec["nz"] = result.normals.T
    kind = {"f4": "float", "f8": "double", "u1": "uchar", "i4": "int"}
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment ScanQC comparison (" + result.method + ", reference frame)\n"
        f"element vertex {len(rec)}\n"
        + "".join(f"property {kind[rec.dtype[n].str[1:]]} {n}\n" for n in rec.dtype.names)
        + "end_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(memoryview(rec).cast("B"))
