"""Per-pair and per-scan reports of a stitch: every measured pair with its fate and figures, and
every input scan with its pose or the specific reason it was left out."""

from __future__ import annotations

from scanqc.registration.multiview.results import ScanReport, StitchEdge


def edges_out(prepared, results, kept, rejected, overlap, info, figures, tau) -> list[StitchEdge]:
    """Every measured pair (global registrations) and every pair the joint ICP used, with its fate
    and its figures at the finest level after refinement."""
    out = []
    for k in sorted(set(results) | set(overlap)):
        r, f = results.get(k), figures.get(k)
        if r is None:
            kind, status = "overlap", "kept"
            reason = f"overlaps {overlap[k]:.2f} under the graph's poses: refined jointly"
            fitness, inl, ov, T = (None if f is None else f.fitness), (None if f is None else f.rmse), overlap[k], None
        else:
            kind = "global"
            fitness, inl, ov, T = r.fitness, r.inlier_rmse, r.overlap, r.T_target_source
            status, reason = _fate(k, r, kept, rejected)
        out.append(
            StitchEdge(
                source=prepared[k[0]].name,
                target=prepared[k[1]].name,
                kind=kind,
                status=status,
                reason=reason,
                fitness=fitness,
                inlier_rmse=inl,
                overlap=ov,
                T_target_source=T,
                information=info.get(k),
                residual_deg=None if f is None else f.residual_deg,
                residual=None if f is None else f.residual,
                final_fitness=None if f is None else f.fitness,
                final_rmse=None if f is None else f.rmse,
                final_plane_rmse_ratio=None if f is None else f.plane_rmse / tau,
            )
        )
    return out


def _fate(k, r, kept, rejected) -> tuple[str, str]:
    if not r.ok:
        return "failed", r.reason
    if k in rejected:
        return "rejected", rejected[k]
    if k in kept:
        return "kept", r.reason
    return "rejected", "outside the placed group"


def _unplaced_reason(i, prepared, results, rejected, unconfirmed) -> str:
    if i in unconfirmed:
        return (
            "placed by the graph, but no overlapping scan confirms it at the finest level "
            "(enough overlap with surfaces that coincide): left out"
        )
    tried = [(k, r) for k, r in results.items() if i in k]
    if not tried:
        return "not registered"

    def other(k):
        return prepared[k[1] if k[0] == i else k[0]].name

    why = f"no trusted overlap with any other scan ({len(tried)} pair(s) tried"
    dropped = [k for k, r in tried if r.ok and k in rejected]
    if dropped:
        why += f"; coarse match with {other(dropped[0])} rejected: {rejected[dropped[0]]}"
    failed = [(k, r) for k, r in tried if not r.ok]
    if failed:
        k, r = max(failed, key=lambda kr: kr[1].fitness)
        why += f"; best failed: {other(k)}, fitness {r.fitness:.2f}: {r.reason}"
    if any(r.ok and k not in rejected for k, r in tried):
        why += "; it matches only scans outside the main group"
    return why + ")"


def scan_reports(
    prepared, poses: dict, views: dict, skipped: dict, order, *, results=None, rejected=None, unconfirmed=()
) -> tuple[ScanReport, ...]:
    """One report per input, in input order: placed (pose and viewpoint), unplaced (why), and the
    inputs left out before registration (``skipped``: duplicates, unreadable files)."""
    by_name = {}
    for i, p in enumerate(prepared):
        if i in poses:
            vp = views.get(i)
            by_name[p.name] = ScanReport(
                name=p.name,
                status="placed",
                reason="placed",
                n_points=p.n_input,
                spacing=p.spacing,
                T_world_scan=poses[i],
                viewpoint=None if vp is None else vp[0],
                viewpoint_estimated=None if vp is None else vp[1],
            )
        else:
            why = _unplaced_reason(i, prepared, results or {}, rejected or {}, unconfirmed)
            by_name[p.name] = ScanReport(
                name=p.name, status="unplaced", reason=why, n_points=p.n_input, spacing=p.spacing
            )
    by_name.update(skipped)
    named = set(order)
    return tuple(by_name[nm] for nm in order if nm in by_name) + tuple(v for k, v in by_name.items() if k not in named)
