"""Many scans to one consistent model: the orchestrator over the stages.

    inputs (prepare, one voxel) -> pairs (FPFH similarity, global registration of the most similar,
    more until connected) -> tree (maximum spanning tree, cycle check, every edge confirmed at the
    finest level) -> graph (Open3D pose graph, residual check) -> refine (joint multi-view ICP)
    -> confirm (each scan by an overlapping pair) -> fuse (merged cloud, TSDF / Poisson)

The world frame is the first scan's (``T_world_scan`` per scan). Scans that connect to nothing are
reported and left out, never placed at random; edges that disagree with the graph are rejected
and reported with their figures.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.config import StitchConfig
from scanqc.registration.errors import ParameterError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.multiview.confirm import confirmed_scans, consistent_tree, final_figures
from scanqc.registration.multiview.fuse import fuse
from scanqc.registration.multiview.graph import optimize_graph
from scanqc.registration.multiview.inputs import (
    ScanSet,
    file_names,
    prepare_scans,
    read_scans,
    scales,
    stored_poses,
    unique_names,
)
from scanqc.registration.multiview.pairs import PairBook, candidate_pairs, similarity, to_file
from scanqc.registration.multiview.refine import multiview_voxels, overlapping_pairs, refine_poses
from scanqc.registration.multiview.report import edges_out, scan_reports
from scanqc.registration.multiview.results import ScanReport, StitchResult
from scanqc.registration.multiview.tree import placement

Progress = Callable[[str, float, str], None]


class _Clock:
    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.timings: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = now - self.last
        self.last = now

    def total(self) -> dict:
        return {**self.timings, "total_s": time.perf_counter() - self.start}


def stitch_files(
    paths: Sequence[str | os.PathLike],
    *,
    names: Sequence[str] | None = None,
    config: StitchConfig = StitchConfig(),
    seed: int = 0,
    on_progress: Progress | None = None,
) -> StitchResult:
    """Load the files (an unreadable one is reported and left out) and :func:`stitch` them.
    Scans are named by ``names`` when given (an upload's own name), else by file name (the path as
    given when two share a name)."""
    if not paths:
        raise ParameterError("no scans given")
    if names is not None and len(names) != len(paths):
        raise ParameterError(f"{len(names)} names for {len(paths)} files")
    names = file_names(paths) if names is None else unique_names([str(n) for n in names])
    clouds, skipped = read_scans(paths, names, on_progress or (lambda stage, frac, msg: None))
    return stitch(clouds, config=config, seed=seed, on_progress=on_progress, skipped=skipped, _order=names)


def stitch(
    clouds: Sequence[PointCloud | NDArray],
    *,
    names: Sequence[str] | None = None,
    config: StitchConfig = StitchConfig(),
    seed: int = 0,
    on_progress: Progress | None = None,
    viewpoints: dict[str, NDArray] | None = None,
    skipped: Sequence[ScanReport] = (),
    _order: Sequence[str] | None = None,
) -> StitchResult:
    """Stitch scans (PointClouds or (N, 3) arrays, same units) into one frame, the first scan's.

    ``viewpoints`` optionally gives a scan's sensor position (its own frame) by name; else the file's
    own (PCD VIEWPOINT) is used; without either the TSDF viewpoint is estimated from the normals and
    the result says so."""
    say = on_progress or (lambda stage, frac, msg: None)
    if not isinstance(config, StitchConfig):
        raise ParameterError("config must be a StitchConfig")
    names = _names(clouds, names)
    clock = _Clock()
    say("preprocess", 0.05, f"preparing {len(clouds)} scans")
    scans = prepare_scans(clouds, names, config, skipped=skipped, order=_order, viewpoints=viewpoints)
    clock.lap("preprocess_s")
    P = list(scans.prepared)
    if len(P) < 2:
        return _failed(scans, f"only {len(P)} usable scan(s): need at least two", clock, float("nan"), float("nan"))
    sc = scales(P, config)
    scans, feats = _features(scans, sc, say)
    P = list(scans.prepared)
    if len(P) < 2:
        return _failed(scans, f"only {len(P)} usable scan(s): need at least two", clock, sc.voxel, sc.finest)
    cand = candidate_pairs(similarity(feats, seed=seed), config.candidates_per_scan)
    clock.lap("features_s")
    guesses, notes = stored_poses(clouds, P)
    book = PairBook(prepared=P, config=sc.pair_config, seed=seed, guesses=guesses)
    n_first = max(1, len(P) * config.candidates_per_scan)
    pw = consistent_tree(
        book,
        cand,
        config,
        finest=sc.finest,
        say=lambda m: say("pairs", 0.15 + 0.35 * min(1.0, len(book.results) / n_first), m),
    )
    clock.lap("pairs_s")
    where = placement(len(P), pw.usable(), pw.tree, pw.local)
    clock.lap("graph_s")
    if len(where.placed) < 2:
        edges = edges_out(P, pw.results, set(), pw.rejected, {}, {}, {}, 1.0)
        return _failed(
            scans,
            "no two scans could be registered with confidence",
            clock,
            sc.voxel,
            sc.finest,
            edges=edges,
            pw=pw,
            similarity=cand.similarity,
        )
    return _place(scans, sc, pw, where, cand.similarity, config, clock, say, notes=notes + _stored_note(book))


def _stored_note(book: PairBook) -> list[str]:
    """What the stored poses came to: how many pairs they started and held, those a registration
    corrected (by how much) and those replaced by a registration from scratch."""
    if not book.stored:
        return []
    name = lambda k: f"{book.prepared[k[0]].name} -> {book.prepared[k[1]].name}"  # noqa: E731
    items = sorted(book.stored.items())
    held = sum(v[0] == "held" for _, v in items)
    out = f"stored poses: {held} of {len(items)} pairs held as the file gives them"
    fixed = [f"{name(k)} ({v[1]:.3g} deg, {v[2]:.3g} off)" for k, v in items if v[0] == "corrected"]
    gone = [name(k) for k, v in items if v[0] == "replaced"]
    out += f"; corrected by ICP: {', '.join(fixed)}" if fixed else ""
    out += f"; wrong beyond ICP's reach, registered from scratch: {', '.join(gone)}" if gone else ""
    return [out]


def _place(scans: ScanSet, sc, pw, where, S, config: StitchConfig, clock: _Clock, say, notes=()) -> StitchResult:
    """Graph, joint refinement, per-scan confirmation and fusion of the placed group."""
    P, placed, root = list(scans.prepared), list(where.placed), where.root
    warnings = list(notes) + (
        []
        if root == 0
        else [f"the first scan {P[0].name} connects to no other scan: the world frame is {P[root].name}'s"]
    )
    say("optimize", 0.6, "pose graph optimization")
    graph = optimize_graph(
        P, pw.usable(), pw.tree, placed, root, where.poses, pw.local, voxel=sc.voxel, finest=sc.finest, config=config
    )
    rejected = {**pw.rejected, **graph.rejected}
    clock.lap("optimize_s")
    overlap = overlapping_pairs(P, placed, graph.poses, graph.keys, voxel=sc.voxel, min_overlap=config.min_pair_overlap)
    ref = refine_poses(
        P,
        placed,
        root,
        graph.poses,
        overlap,
        voxels=multiview_voxels(sc.voxel, sc.finest),
        iterations=config.multiview_iterations,
        kernel=sc.pair_config.kernel,
        say=lambda f, m: say("multiview", f, m),
    )
    clock.lap("multiview_s")
    tau = 2.0 * sc.finest
    figures, unconfirmed = _confirm(P, placed, root, ref.poses, pw, overlap, sc, tau)
    placed = [i for i in placed if i not in unconfirmed]
    poses = {i: ref.poses[i] for i in placed}
    edges = edges_out(P, pw.results, set(graph.keys), rejected, overlap, graph.information, figures, tau)
    fusion = fuse(
        P,
        placed,
        root,
        poses,
        finest=sc.finest,
        sensors=scans.sensors,
        config=config,
        say=lambda f, m: say("fusion", f, m),
    )
    clock.timings.update(merge_s=fusion.merge_s, fusion_s=fusion.fusion_s)
    file_poses = {i: to_file(poses[i], P[i], P[root]) for i in placed}
    left = [P[i].name for i in range(len(P)) if i not in file_poses]
    left += [s.name for s in scans.skipped.values() if s.status in ("unreadable", "unplaced")]
    unreadable = any(s.status in ("unreadable", "unplaced") for s in scans.skipped.values())
    reason = f"{len(placed)} scans placed in {P[root].name}'s frame with {len(graph.keys)} consistent edges"
    reason += f"; left out: {', '.join(left)}" if left else ""
    return StitchResult(
        status="ok" if len(file_poses) == len(P) and not unreadable else "partial",
        reason=reason,
        world=P[root].name,
        poses={P[i].name: T for i, T in file_poses.items()},
        scans=scan_reports(
            P,
            file_poses,
            fusion.views,
            scans.skipped,
            scans.order,
            results=pw.results,
            rejected=rejected,
            unconfirmed=unconfirmed,
        ),
        edges=tuple(edges),
        voxel_size=sc.voxel,
        finest_voxel=sc.finest,
        multiview=ref.report,
        mesh=fusion.mesh,
        merged_points=fusion.merged_points,
        merged_normals=fusion.merged_normals,
        timings=clock.total(),
        warnings=tuple(warnings) + fusion.warnings,
        similarity=_similarity_dict(P, S),
        repair=fusion.repair,
    )


def _confirm(P, placed, root, poses, pw, overlap, sc, tau: float):
    """Each placed scan confirmed against its neighbours at the finest level, under the refined poses:
    (the pairs' figures, the scans that could not be confirmed)."""
    fine = {i: P[i].level(sc.finest) for i in placed}
    thin = {
        i: fine[i].points
        if len(fine[i]) <= 3000
        else fine[i].points[np.sort(np.random.default_rng(len(fine[i])).choice(len(fine[i]), size=3000, replace=False))]
        for i in placed
    }
    figures = final_figures(fine, thin, poses, set(pw.results) | set(overlap), pw.local, len(P), tau)
    ok = confirmed_scans(figures, overlap, sc.pair_config, tau)
    return figures, [i for i in placed if i != root and i not in ok]


def _features(scans: ScanSet, sc, say) -> tuple[ScanSet, list]:
    """FPFH of every scan at the common voxel; a scan with too few points there (a small part among
    large scans, a sparse cloud) is left out with its reason, and the rest go on."""
    from dataclasses import replace

    from scanqc.registration.errors import InputError

    kept, feats, skipped = [], [], dict(scans.skipped)
    for k, p in enumerate(scans.prepared):
        say("features", 0.05 + 0.1 * k / len(scans.prepared), f"FPFH {p.name}")
        try:
            feats.append(p.features(sc.voxel, sc.pair_config.fpfh_radius_factor * sc.voxel))
        except InputError as exc:
            skipped[p.name] = ScanReport(
                name=p.name,
                status="unplaced",
                n_points=p.n_input,
                spacing=p.spacing,
                reason=f"cannot be used at the common voxel {sc.voxel:.4g} of these scans ({exc.reason}): "
                "a much smaller object or a far sparser scan than the others",
            )
            continue
        kept.append(p)
    return replace(scans, prepared=tuple(kept), skipped=skipped), feats


def _names(clouds, names) -> list[str]:
    if names is None:
        names = [getattr(c, "name", "") or f"scan{k}" for k, c in enumerate(clouds)]
    if len(names) != len(clouds):
        raise ParameterError(f"{len(names)} names for {len(clouds)} clouds")
    return unique_names(list(names))


def _similarity_dict(P, S) -> dict:
    return {P[i].name: {P[j].name: float(S[i, j]) for j in range(len(P)) if j != i} for i in range(len(P))}


def _failed(
    scans: ScanSet, reason: str, clock: _Clock, voxel: float, finest: float, *, edges=(), pw=None, similarity=None
) -> StitchResult:
    P = list(scans.prepared)
    return StitchResult(
        status="failed",
        reason=reason,
        world=None,
        poses={},
        scans=scan_reports(
            P,
            {},
            {},
            scans.skipped,
            scans.order,
            results=None if pw is None else pw.results,
            rejected=None if pw is None else pw.rejected,
        ),
        edges=tuple(edges),
        voxel_size=float(voxel),
        finest_voxel=float(finest),
        multiview=None,
        mesh=None,
        merged_points=None,
        merged_normals=None,
        timings=clock.total(),
        similarity=None if similarity is None else _similarity_dict(P, similarity),
    )
