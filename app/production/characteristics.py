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
    unit: str = ""  # what the value is in: the CAD's length unit, "%", "deg"
    rank: int = 0  # where it comes in a list: the drawing's items first, in the drawing's order; then the rest


DRAWING, SURFACE, NAMED, FEATURES = 0, 10_000, 20_000, 30_000  # rank bands


def characteristics(result, summary: dict, cad_vertices) -> list[Characteristic]:
    """The characteristics of one inspection (nothing for an inspection that failed: it measured nothing)."""
    if not result.ok:
        return []
    from scanqc.app.report.names import feature_names

    tol = result.config.tolerance
    dev = np.asarray(result.deviations)
    st = summary["stats"]
    u = result.units.get("cad_units") or ""
    L = 1e-6 * float(np.linalg.norm(np.ptp(cad_vertices, axis=0)))  # a length's resolution
    out = []
    for k, g in enumerate(summary.get("gdt") or []):  # the drawing's items first, as the drawing lists them
        if g.get("measured") is not None:
            limit = float(g.get("tolerance_applied", g["tolerance"]))
            out.append(Characteristic(g["name"], float(g["measured"]), None, limit, g["verdict"], L, u, DRAWING + k))
    for k, d in enumerate(summary.get("dimensions") or [], start=len(out)):
        if d.get("measured") is not None and d.get("lower") is not None:
            lo, hi = float(d["nominal"] - d["lower"]), float(d["nominal"] + d["upper"])
            unit = "deg" if d["kind"] in ("angle", "angle_between") else u
            out.append(
                Characteristic(d["name"], float(d["measured"]), lo, hi, d["verdict"], L, unit, DRAWING + 100 + k)
            )
    out += [
        Characteristic("deviation mean", float(st["mean"]), float(tol.lower), float(tol.upper), None, L, u, SURFACE),
        Characteristic(
            "deviation p95 |d|",
            float(np.percentile(np.abs(dev), 95)),
            None,
            float(max(tol.upper, -tol.lower)),
            None,
            L,
            u,
            SURFACE + 1,
        ),
        Characteristic(
            "within tolerance %",
            float(st["within_tolerance_pct"]),
            float(result.config.pass_pct),
            None,
            summary.get("verdict"),
            100.0 / max(len(dev), 1),
            "%",
            SURFACE + 2,
        ),
    ]
    named = feature_names(summary)
    for k, f in enumerate(summary.get("features") or []):
        m = f.get("measured") or {}
        out += [
            Characteristic(
                f"{named[f['id']]}: {key}",
                float(m[key]),
                None,
                None,
                None,
                1e-6 if key == "angle_deg" else L,
                "deg" if key == "angle_deg" else u,
                FEATURES + 10 * k + j,
            )
            for j, key in enumerate(SIZES + FORMS)
            if m.get(key) is not None
        ]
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
    u = result.units.get("cad_units") or ""
    L = 1e-6 * float(np.linalg.norm(np.ptp(X, axis=0)))
    tree = cKDTree(X)
    out, report = [], []
    for c in plan.callouts:
        dist, i = tree.query(np.asarray(c.point), distance_upper_bound=3 * max(result.scan_spacing, 1e-12))
        if np.isfinite(dist):
            out.append(
                Characteristic(
                    f"callout {c.name}", float(d[i]), float(tol.lower), float(tol.upper), None, L, u, NAMED + len(out)
                )
            )
            report.append({"point": X[i].tolist(), "deviation": float(d[i]), "note": c.name})
    for r in plan.regions:
        idx = tree.query_ball_point(np.asarray(r.center), r.radius)
        if idx:
            v = d[np.asarray(idx)]
            out += [
                Characteristic(
                    f"region {r.name} mean",
                    float(v.mean()),
                    float(tol.lower),
                    float(tol.upper),
                    None,
                    L,
                    u,
                    NAMED + len(out),
                ),
                Characteristic(
                    f"region {r.name} max |d|",
                    float(np.abs(v).max()),
                    None,
                    float(max(tol.upper, -tol.lower)),
                    None,
                    L,
                    u,
                    NAMED + len(out) + 1,
                ),
            ]
    return out, report
