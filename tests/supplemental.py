"""A STEP AP242 file with a tolerance on supplemental geometry, written from a NIST part: a line element
(a ``TRIMMED_CURVE`` on a ``LINE``) in a ``CONSTRUCTIVE_GEOMETRY_REPRESENTATION`` related to the part's
B-rep, a ``SHAPE_ASPECT`` whose ``GEOMETRIC_ITEM_SPECIFIC_USAGE`` names that curve, and a tolerance on the
aspect, as the CAx-IF recommended practices for supplemental geometry and PMI write them (NIST's CTC-05
straightness is so placed)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np


def segment_on_face(mesh, face: int, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The longest segment through a planar face's centroid along its principal direction that stays on the
    face, ``margin`` short of its boundary at each end (CAD units)."""
    brep = mesh.brep
    T = np.flatnonzero(brep.triangle_face == face)
    V = mesh.vertices[mesh.faces[T]]  # (t, 3, 3)
    c = V.reshape(-1, 3).mean(0)
    n = np.asarray(brep.face(face).params["normal"], float)
    _, _, Vt = np.linalg.svd(V.reshape(-1, 3) - c)
    d = Vt[0] - (Vt[0] @ n) * n
    d /= np.linalg.norm(d)
    e = np.cross(n, d)
    uv = np.stack([(V - c) @ d, (V - c) @ e], axis=-1)  # (t, 3, 2)
    ts = np.linspace(-2 * np.ptp(uv[..., 0]), 2 * np.ptp(uv[..., 0]), 4001)
    inside = np.array([_in_triangles(uv, np.array([t, 0.0])) for t in ts])
    mid = int(np.argmin(np.abs(ts)))
    lo = hi = mid
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    while hi < len(ts) - 1 and inside[hi + 1]:
        hi += 1
    return c + (ts[lo] + margin) * d, c + (ts[hi] - margin) * d


def _in_triangles(uv: np.ndarray, q: np.ndarray) -> bool:
    a, b, c = uv[:, 0], uv[:, 1], uv[:, 2]

    def side(p0, p1):
        return (p1[:, 0] - p0[:, 0]) * (q[1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (q[0] - p0[:, 0])

    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    return bool(np.any(((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))))


def _num(x: float) -> str:
    return repr(float(x)).replace("e", "E")


def with_line_element(
    src: Path,
    dst: Path,
    a,
    b,
    value: float,
    *,
    kind: str = "STRAIGHTNESS_TOLERANCE",
    trims: str = "cartesian",
    inch: bool = False,
) -> Path:
    """``src`` with one tolerance of ``kind`` and ``value`` (file units; ``inch``: in inches, its measure's own
    unit) on the line element from ``a`` to ``b`` (file units). ``trims``: "cartesian" (points) or "parameter"
    (LINE parameters)."""
    text = Path(src).read_text(errors="replace")
    ids = [int(i) for i in re.findall(r"^#(\d+)\s*=", text, re.M)]
    rep = re.search(r"^#(\d+)=ADVANCED_BREP_SHAPE_REPRESENTATION\('[^']*',\([^)]*\),#(\d+)\);", text, re.M)
    pds = re.search(r"^#(\d+)=PRODUCT_DEFINITION_SHAPE\(", text, re.M)
    unit = re.search(r"MEASURE_WITH_UNIT\(LENGTH_MEASURE\([^)]*\),#(\d+)\)", text)
    assert rep and pds and unit, "the source file lacks a B-rep representation, a product shape or a length unit"
    a, b = np.asarray(a, float), np.asarray(b, float)
    L = float(np.linalg.norm(b - a))
    d = (b - a) / L
    k = max(ids) + 1
    i = {name: k + j for j, name in enumerate("pa pb dir vec line curve cgr rel aspect gisu measure tol inch".split())}
    own = f"#{i['inch']}" if inch else f"#{unit.group(1)}"
    t1, t2 = (
        (f"#{i['pa']}", f"#{i['pb']}")
        if trims == "cartesian"
        else ("PARAMETER_VALUE(0.)", f"PARAMETER_VALUE({_num(L)})")
    )
    rows = [
        f"#{i['pa']}=CARTESIAN_POINT('',({','.join(map(_num, a))}));",
        f"#{i['pb']}=CARTESIAN_POINT('',({','.join(map(_num, b))}));",
        f"#{i['dir']}=DIRECTION('',({','.join(map(_num, d))}));",
        f"#{i['vec']}=VECTOR('',#{i['dir']},1.);",
        f"#{i['line']}=LINE('',#{i['pa']},#{i['vec']});",
        f"#{i['curve']}=TRIMMED_CURVE('line element',#{i['line']},({t1}),({t2}),.T.,"
        f"{'.CARTESIAN.' if trims == 'cartesian' else '.PARAMETER.'});",
        f"#{i['cgr']}=CONSTRUCTIVE_GEOMETRY_REPRESENTATION('supplemental geometry',(#{i['curve']}),#{rep.group(2)});",
        f"#{i['rel']}=CONSTRUCTIVE_GEOMETRY_REPRESENTATION_RELATIONSHIP('supplemental geometry','',"
        f"#{rep.group(1)},#{i['cgr']});",
        f"#{i['aspect']}=SHAPE_ASPECT('','',#{pds.group(1)},.F.);",
        f"#{i['gisu']}=GEOMETRIC_ITEM_SPECIFIC_USAGE('','',#{i['aspect']},#{i['cgr']},#{i['curve']});",
        f"#{i['measure']}=(LENGTH_MEASURE_WITH_UNIT()MEASURE_REPRESENTATION_ITEM()"
        f"MEASURE_WITH_UNIT(LENGTH_MEASURE({_num(value)}),{own})REPRESENTATION_ITEM(''));",
        f"#{i['tol']}={kind}('Supplemental.1','',#{i['measure']},#{i['aspect']});",
    ]
    if inch:
        rows.append(f"#{i['inch']}=(CONVERSION_BASED_UNIT('INCH',#{unit.group(1)})LENGTH_UNIT()NAMED_UNIT(*));")
    end = text.rfind("ENDSEC;")
    Path(dst).write_text(text[:end] + "\n".join(rows) + "\n" + text[end:])
    return Path(dst)


def generatrix_on_face(mesh, face: int, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """A generatrix (a line element along the axis) of a cylindrical face, through the middle of its arc and
    ``margin`` short of its ends (CAD units)."""
    p = mesh.brep.face(face).params
    c, d, R = np.asarray(p["axis_point"], float), np.asarray(p["axis_dir"], float), p["diameter"] / 2
    V = mesh.vertices[np.unique(mesh.faces[mesh.brep.triangle_face == face])]
    h = (V - c) @ d
    radial = (V - c) - np.outer(h, d)
    u = radial.mean(0)
    u = u if np.linalg.norm(u) > 1e-6 * R else radial[0]
    u = u / np.linalg.norm(u)
    return c + (h.min() + margin) * d + R * u, c + (h.max() - margin) * d + R * u
