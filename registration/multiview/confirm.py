"""Confirmation at the finest level: a tree edge is refined there and must pass the trust rule
(:func:`scanqc.registration.pairwise.verify.verify`), and after the multi-view refinement every scan needs a pair
that passes it too."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanqc.registration.config import IcpLevel, StitchConfig
from scanqc.registration.icp import refine_levels
from scanqc.registration.multiview.graph import GraphEdge, edge_residual
from scanqc.registration.multiview.pairs import Candidates, PairBook, Pairwise
from scanqc.registration.multiview.tree import Key, cycle_check, spanning_tree
from scanqc.registration.pairwise.pipeline import PreparedCloud
from scanqc.registration.pairwise.verify import Agreement, measure, verify
from scanqc.registration.transforms import Transform, invert


def confirm_edge(
    src: PreparedCloud, tgt: PreparedCloud, T_local: Transform, *, finest: float, config
) -> tuple[Transform | None, str]:
    """Refine a coarse edge directly at the finest level (it is good to a fraction of the global
    voxel); returns the refined pose, or None with the reason when its surfaces do not coincide."""
    s_lv, t_lv = src.level(finest), tgt.level(finest)
    levels = (IcpLevel(voxel=float(finest), max_iterations=15, max_source_points=1500),)
    T = refine_levels([s_lv], [t_lv], levels, T_init=T_local, kernel=config.kernel).T_target_source
    a = measure(s_lv, t_lv, T, 2.0 * finest, both_ways=False)
    if verify(a, min_fitness=config.min_fitness, max_plane_rmse_ratio=config.max_plane_rmse_ratio).trusted:
        return T, ""
    return None, (
        f"not confirmed at the finest level (voxel {finest:.3g}): fitness {a.fitness:.2f}, point-to-plane RMSE "
        f"{a.plane_rmse:.3g} = {a.plane_ratio:.2f} of the inlier distance"
    )


def consistent_tree(book: PairBook, cand: Candidates, config: StitchConfig, *, finest: float, say) -> Pairwise:
    """Connect the scans, take the maximum spanning tree of the trusted pairs, reject the tree edge
    that more cycles contradict than support (repeatedly), confirm every tree edge at the finest
    level; a confirmation failure rejects the edge and the tree is rebuilt."""
    n = len(book.prepared)
    for i, j in cand.first:
        book.register(i, j, say)
    rot_gate, trans_gate = 3.0 * config.max_edge_rotation_deg, 3.0 * config.max_edge_translation_factor * finest
    while True:
        book.connect(cand.ranked, config.max_attempts_per_scan, say)
        while True:
            tree, non_tree = spanning_tree(n, book.usable(), book.weight)
            cycles = cycle_check(n, tree, non_tree, book.local, rot_gate=rot_gate, trans_gate=trans_gate)
            worst = cycles.worst()
            if worst is None:
                break
            book.rejected[worst] = (
                f"inconsistent with {cycles.blame[worst]} cycle(s) of the graph (supported by {cycles.support[worst]})"
            )
        newly = False
        for k in tree:
            if k in book.confirmed:
                continue
            s, t = k
            say(f"checking {book.prepared[s].name} -> {book.prepared[t].name} at the finest level")
            T, why = confirm_edge(book.prepared[s], book.prepared[t], book.local[k], finest=finest, config=book.config)
            if T is not None:
                book.confirmed.add(k)
                book.local[k] = T
            else:
                book.rejected[k] = why
                newly = True
        if not newly:
            break
    book.rejected.update(cycles.loop_rejected)
    return book.freeze(tree)


@dataclass(frozen=True)
class PairFigures:
    """A pair's agreement at the finest level under the final poses, and its residual against them."""

    fitness: float
    rmse: float
    plane_rmse: float
    residual_deg: float | None
    residual: float | None


def final_figures(
    levels: dict, thin: dict, poses: dict, keys, local: dict, n: int, tau: float
) -> dict[Key, PairFigures]:
    """Figures of every pair (both scans placed) measured on the thinned source against the full
    finest level of the target."""
    out = {}
    for s, t in sorted(keys):
        if s not in poses or t not in poses:
            continue
        T_ts = invert(poses[t]) @ poses[s]
        a = measure(levels[s], levels[t], T_ts, tau, both_ways=False, source_points=thin[s])
        rd, rt = (None, None)
        if (s, t) in local:
            rd, rt = edge_residual(
                [poses.get(i, np.eye(4)) for i in range(n)], GraphEdge(s, t, local[(s, t)], np.eye(6), True)
            )
        out[(s, t)] = PairFigures(fitness=a.fitness, rmse=a.rmse, plane_rmse=a.plane_rmse, residual_deg=rd, residual=rt)
    return out


def confirmed_scans(figures: dict[Key, PairFigures], overlap: dict, config, tau: float) -> set[int]:
    """Scans with at least one overlapping pair that passes the trust rule at the finest level."""
    ok: set[int] = set()
    for k, f in figures.items():
        a = Agreement(fitness=f.fitness, overlap=float("nan"), rmse=f.rmse, plane_rmse=f.plane_rmse, tau=tau)
        if (
            k in overlap
            and verify(a, min_fitness=config.min_fitness, max_plane_rmse_ratio=config.max_plane_rmse_ratio).trusted
        ):
            ok.update(k)
    return ok
