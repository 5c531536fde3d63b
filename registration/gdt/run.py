"""Where an inspection meets its features: the band the points are assigned with, the drawing's
verdict folded into the part's, and the move of the scan onto its datums (``--align datums``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from scanqc.registration.errors import Outcome, Problem
from scanqc.registration.gdt.evaluate import decide
from scanqc.registration.gdt.part import inspect_part
from scanqc.registration.gdt.rps import rps_transform
from scanqc.registration.transforms import apply


def part_of(X, field_, cad, surface, config, spacing: float, fit):
    """Features and GD&T. A point is assigned to its closest face when within the band: three
    tolerances, ten fit RMS or 0.2 % of the part's size, whichever is largest (so a tight map
    tolerance never clips a displaced feature's points into a nominal-looking fit)."""
    segments = cad.brep is None
    if segments:
        cad = segmented(cad)
        if cad is None:
            return None
    tol = max(abs(config.tolerance.upper), abs(config.tolerance.lower))
    rms = fit.rms if fit is not None else 0.0
    size = float(np.linalg.norm(np.ptp(cad.vertices, axis=0)))
    part = inspect_part(
        X,
        field_.signed,
        field_.face,
        cad,
        surface,
        band=max(3 * tol, 10 * rms, 2e-3 * size),
        spacing=spacing,
        fit_rms=rms,
        rule=config.decision_rule,
        n_fit=fit.n_points if fit is not None else 0,
        form_filter=config.form_filter,
        standard=config.standard,
        size_methods=config.size_method_map(),
    )
    if segments:  # a freeform region of a segmented mesh is no feature of its design
        part = replace(part, features=tuple(f for f in part.features if f.kind != "freeform"))
    return part


def by_rule(part, rule: str):
    """The same measurements judged by another decision rule (simple, or ISO 14253-1 with the expanded
    uncertainty): every evaluated characteristic and size decided again, nothing measured again."""
    if part is None or rule == part.decision_rule:
        return part

    def gdt(g):
        if g.measured is None or g.tolerance_applied is None:
            return g
        return replace(g, verdict=decide(g.measured, g.uncertainty or 0.0, g.tolerance_applied, rule=rule))

    def size(d):
        if d.measured is None or d.lower is None or d.upper is None:
            return d
        hi, lo = d.nominal + d.upper, d.nominal - d.lower
        return replace(d, verdict=decide(d.measured, d.uncertainty or 0.0, hi, lo, rule=rule))

    return replace(
        part, gdt=tuple(map(gdt, part.gdt)), dimensions=tuple(map(size, part.dimensions)), decision_rule=rule
    )


def segmented(mesh):
    """The mesh with the B-rep of its segmentation into primitives (scanqc.registration.cad.segment), or
    None for a mesh that is no CAD tessellation (a scanned or organic surface)."""
    from scanqc.registration.cad.segment import looks_like_cad, segment

    if not looks_like_cad(mesh):
        return None
    return replace(mesh, brep=segment(mesh))


def with_drawing(part, verdict: str) -> tuple[str, Problem | None]:
    """A characteristic of the drawing out of tolerance rejects the part, whatever the map says: the verdict,
    and the note that says which (None when none fails)."""
    failing = [g.name for g in (*part.gdt, *part.dimensions) if g.verdict == "fail"] if part is not None else []
    if not failing:
        return verdict, None
    return "fail", Problem(
        "drawing_fails", f"out of tolerance on the drawing: {', '.join(failing)}", {"names": failing}
    )


def on_datums(part, X, cad, surface, config, spacing: float, fit) -> Outcome[tuple]:
    """(T, moved points, their deviation field, the features measured again) with the scan moved
    so its simulated datums lie on the nominal ones; or why that cannot be done."""
    fr = part.datum_frame
    if fr is None:
        return Outcome.refused(
            "datums_unavailable", "a datum alignment needs datums, and this part's PMI references none"
        )
    if fr.T is None:
        return Outcome.refused(
            "datums_unavailable", f"the datums {'|'.join(fr.datums)} could not be set up: {fr.reason}", datums=fr.datums
        )
    X2 = apply(fr.T, X)
    field2 = surface.signed_distance(X2, closest=bool(config.sections))
    return Outcome.of((fr.T, X2, field2, part_of(X2, field2, cad, surface, config, spacing, fit)))


def realign(X, field_, cad, surface, config, spacing: float, fit, say):
    """Features on the best fit, then the pose the request asks for: (T, X, field, part, note, problem). ``T``
    moves the best-fitted scan further (identity for the best fit); ``note`` says how the map was placed (None
    for the best fit); ``problem`` is why the asked alignment cannot be done (the inspection is then not
    inspected), else None."""
    eye = np.eye(4)
    part = None
    if config.features and (cad.brep is not None or config.reference != "datums"):
        say("gdt", 0.8, "measuring the features and the GD&T of the drawing")
        part = part_of(X, field_, cad, surface, config, spacing, fit)  # None: a freeform mesh, no features
    if config.reference == "best-fit":
        return eye, X, field_, part, None, None
    if config.reference == "datums":
        if part is None or cad.brep is None:
            why = Problem("datums_unavailable", "a datum alignment needs a STEP part with its datums (PMI)")
            return eye, X, field_, part, None, why
        say("gdt", 0.9, "moving the scan onto its datums")
        moved = on_datums(part, X, cad, surface, config, spacing, fit)
        if not moved.ok:
            return eye, X, field_, part, None, moved.problem
        datums = moved.value[3].datum_frame.datums
        note = Problem("on_datums", f"map on the datums {'|'.join(datums)}", {"datums": list(datums)})
        return (*moved.value, note, None)
    say("gdt", 0.9, "moving the scan onto its reference points")
    T = rps_transform(X, surface, config.rps, radius=max(10.0 * spacing, 1e-12))
    if not T.ok:
        return eye, X, field_, part, None, T.problem
    X2 = apply(T.value, X)
    field2 = surface.signed_distance(X2, closest=bool(config.sections))
    part2 = part_of(X2, field2, cad, surface, config, spacing, fit) if part is not None else None
    note = Problem("on_rps", f"map on {len(config.rps)} RPS points", {"points": len(config.rps)})
    return T.value, X2, field2, part2, note, None
