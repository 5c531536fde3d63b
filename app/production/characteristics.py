"""What a plan tracks on every part: one value per characteristic, with its specification limits.

- the inspection's statistics: mean deviation (limits: the tolerance band), p95 of |deviation|
  (upper limit: the band's larger side), the share within tolerance (lower limit: the pass share);
- each measured feature's size (diameter / radius / width, no limits: the drawing's sizes are the
  dimensions) and form (cylindricity, flatness, ...; no limits);
- each GD&T item's measured value (upper limit: its tolerance) and each toleranced dimension's
  measured size (its limits).

Each has a resolution, the least change that is a change of the part: 1e-6 of the part's diagonal for
lengths (the best fit converges to about that, so smaller differences between two scans of one part
are the method's, not the process's), one point's share for the share within tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIZES = ("diameter", "radius", "width", "angle_deg")
FORMS = ("cylindricity", "flatness", "sphericity", "circularity", "conicity")


@dataclass(frozen=True)
class Characteristic:
    name: str
    value: float
    lsl: float | None
    usl: float | None
    verdict: str | None = None
    resolution: float = 0.0


def characteristics(result, summary: dict, cad_vertices) -> list[Characteristic]:
    """The characteristics of one inspection (nothing for an inspection that failed: it measured nothing)."""
    if not result.ok:
        return []
    tol = result.config.tolerance
    dev = np.asarray(result.deviations)
    st = summary["stats"]
    L = 1e-6 * float(np.linalg.norm(np.ptp(cad_vertices, axis=0)))  # a length's resolution
    out = [
        Characteristic("deviation mean", float(st["mean"]), float(tol.lower), float(tol.upper), resolution=L),
        Characteristic(
            "deviation p95 |d|",
            float(np.percentile(np.abs(dev), 95)),
            None,
            float(max(tol.upper, -tol.lower)),
            resolution=L,
        ),
        Characteristic(
            "within tolerance %",
            float(st["within_tolerance_pct"]),
            float(result.config.pass_pct),
            None,
            summary.get("verdict"),
            resolution=100.0 / max(len(dev), 1),
        ),
    ]
    for f in summary.get("features") or []:
        m = f.get("measured") or {}
        out += [
            Characteristic(f"{f['id']} {k}", float(m[k]), None, None, resolution=1e-6 if k == "angle_deg" else L)
            for k in SIZES + FORMS
            if m.get(k) is not None
        ]
    for g in summary.get("gdt") or []:
        if g.get("measured") is not None:
            out.append(
                Characteristic(
                    f"{g['name']} {g['kind']}",
                    float(g["measured"]),
                    None,
                    float(g["tolerance"]),
                    g["verdict"],
                    resolution=L,
                )
            )
    for d in summary.get("dimensions") or []:
        if d.get("measured") is not None and d.get("lower") is not None:
            out.append(
                Characteristic(
                    f"{d['name']} {d['kind']}",
                    float(d["measured"]),
                    float(d["nominal"] - d["lower"]),
                    float(d["nominal"] + d["upper"]),
                    d["verdict"],
                    resolution=L,
                )
            )
    return out


def named(plan, result) -> tuple[list[Characteristic], list[dict]]:
    """The plan's callouts (deviation at the nearest scan point within 3 point spacings; not measured
    when none is that close) and regions (mean and largest |deviation| of the points within the ball),
    and the callouts for the part's report."""
    from scipy.spatial import cKDTree

    if not result.ok or not (plan.callouts or plan.regions):
        return [], []
    X, d = np.asarray(result.points_cad), np.asarray(result.deviations)
    tol = result.config.tolerance
    L = 1e-6 * float(np.linalg.norm(np.ptp(X, axis=0)))
    tree = cKDTree(X)
    out, report = [], []
    for c in plan.callouts:
        dist, i = tree.query(np.asarray(c.point), distance_upper_bound=3 * max(result.scan_spacing, 1e-12))
        if np.isfinite(dist):
            out.append(
                Characteristic(f"callout {c.name}", float(d[i]), float(tol.lower), float(tol.upper), resolution=L)
            )
            report.append({"point": X[i].tolist(), "deviation": float(d[i]), "note": c.name})
    for r in plan.regions:
        idx = tree.query_ball_point(np.asarray(r.center), r.radius)
        if idx:
            v = d[np.asarray(idx)]
            out += [
                Characteristic(
                    f"region {r.name} mean", float(v.mean()), float(tol.lower), float(tol.upper), resolution=L
                ),
                Characteristic(
                    f"region {r.name} max |d|",
                    float(np.abs(v).max()),
                    None,
                    float(max(tol.upper, -tol.lower)),
                    resolution=L,
                ),
            ]
    return out, report
