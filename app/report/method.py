"""The report's method section: what actually ran to place the scan on the CAD, in words, read from the
inspection's own fields (how the start pose was found, the global method, the ICP objective, the fit, the
pose search, the reference the map is on). Nothing here is assumed from the defaults."""

from __future__ import annotations

GLOBAL_WORDS = {
    "ransac": "FPFH features matched, RANSAC on the matches (seeded hypotheses, each polished by a short ICP)",
    "fgr": "FPFH features matched, Fast Global Registration on the matches, then RANSAC on the same matches",
    "certified": "FPFH features matched, a certified estimate (the maximum clique of length-consistent pairs, a "
    "truncated least-squares pose, a branch and bound over rotations proving its bound)",
}
ICP_WORDS = {
    "point_to_plane": "point-to-plane ICP",
    "point_to_point": "point-to-point ICP",
    "gicp": "generalized ICP (small_gicp)",
    "colored": "colored ICP (geometry and colour)",
    "ndt": "NDT (normal distributions transform)",
}
KERNEL_WORDS = {"tukey": "Tukey kernel", "huber": "Huber kernel", "none": "no robust kernel"}


def method_summary(result) -> str:
    """One line: how the start pose was found, then the fit and the reference."""
    start = {
        "init": "initial transform given",
        "as_given": "scan as given (already on the CAD)",
        "global": f"global registration ({(result.alignment.global_method if result.alignment else '?').upper()}"
        f" + {ICP_WORDS.get(result.alignment.method, '?') if result.alignment else '?'})",
    }[result.pose_start]
    reference = {"best-fit": "best fit", "datums": "datum alignment", "rps": "RPS alignment"}[result.config.reference]
    flexible = ", flexible part" if result.flexible is not None else ""
    return f"{start}; robust point-to-plane fit to the CAD triangles; map on the {reference}{flexible}"


def method_rows(result) -> list[tuple[str, str]]:
    """(label, sentence) rows: the start pose, the fit, the pose search, the reference."""
    return [
        ("start pose", _start(result)),
        ("best fit", _fit(result)),
        ("pose search", _search(result)),
        ("reference", _reference(result)),
    ]


def _start(result) -> str:
    if result.pose_start == "init":
        return "the initial transform given with the request; no global registration ran"
    if result.pose_start == "as_given":
        return "the scan as given: it already lay on the CAD surface, so no global registration ran"
    a = result.alignment
    cfg = result.config.align
    kernel = KERNEL_WORDS.get(cfg.kernel, cfg.kernel) + (f", {cfg.trim:.0%} trimmed" if cfg.trim else "")
    text = (
        f"global registration to the CAD: {GLOBAL_WORDS.get(a.global_method, a.global_method)}; then "
        f"{ICP_WORDS.get(a.method, a.method)} coarse to fine ({kernel}), voxel {a.voxel_size:.4g}"
    )
    if not a.ok and result.symmetry.has("alignment_undecided"):
        text += "; it could not tell two poses apart, and the fit to the CAD surface decided between them"
    return text


def _fit(result) -> str:
    f = result.fit
    if f is None:
        return "not reached (the start pose could not be trusted)"
    return (
        f"robust point-to-plane fit (Tukey kernel, scale {f.kernel_scale:.4g}) of {f.n_points:,} scan points "
        f"against the CAD's triangles: {f.iterations} iterations ({f.reason}), {100 * f.inlier_fraction:.1f}% "
        f"inliers, RMS {f.rms:.4g}"
    )


def _search(result) -> str:
    s = result.symmetry
    if result.pose_start == "init":
        return "none: a given orientation is the datum"
    if not s.candidates:
        return "not reached"
    text = f"{len(s.candidates)} candidate poses refitted (the part's half-turns and other starts)"
    if s.finding is not None:
        return f"{text}; {s.finding.message}"
    return f"{text}; the first fit was the best"


def _reference(result) -> str:
    how = {p.code: p for p in result.how}
    if result.config.reference == "datums" and "on_datums" in how:
        frame = result.part.datum_frame if result.part is not None else None
        free = f"; free: {', '.join(frame.free)}" if frame is not None and frame.free else ""
        text = (
            f"the drawing's datums {'|'.join(how['on_datums'].details['datums'])}: the scan moved so that its "
            f"simulated datum features lie on the nominal datums{free}"
        )
    elif result.config.reference == "rps" and "on_rps" in how:
        text = f"{how['on_rps'].details['points']} RPS points: the scan moved so that its surface passes through each"
    elif result.config.reference == "best-fit":
        text = "the best fit to the whole surface (no datums)"
    else:
        text = f"{result.config.reference} asked, not reached"
    if "flexible" in how:
        text += f"; {how['flexible'].message}"
    return text
