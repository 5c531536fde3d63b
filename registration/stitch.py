"""Many scans to one consistent model.

    load -> prepare (one voxel for all) -> FPFH similarity -> global registration of the most similar
    pairs until connected -> cycle-consistent spanning tree -> ICP-only loop closures for every pair
    that overlaps under the current poses -> pose graph (Open3D, line-process pruning) + residual
    check -> joint multi-view ICP at the finest level -> fusion (TSDF / Poisson) + merged cloud

The world frame is the first scan's (``T_world_scan`` per scan). Scans that connect to nothing are
reported and left out, never placed at random; edges that disagree with the graph are rejected
and reported with their figures.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .config import IcpLevel, StitchConfig
from .errors import InputError, ParameterError
from .geometry import Mesh, PointCloud
from .io import load_points
from .icp import refine_levels
from .pipeline import PreparedCloud, align_prepared, plane_rmse, prepare
from .posegraph import GraphEdge, MultiviewReport, edge_residual, information, multiview_refine, optimize
from .preprocess import auto_voxel, nearest
from .result import RegistrationResult, jsonable
from .transforms import Transform, apply, invert, rotate, translation

log = logging.getLogger(__name__)

Progress = Callable[[str, float, str], None]


@dataclass(frozen=True, eq=False)
class ScanReport:
    """What happened to one input scan."""

    name: str
    status: str  # "placed" | "unplaced" | "duplicate" | "unreadable"
    reason: str
    n_points: int = 0
    spacing: float | None = None
    T_world_scan: Transform | None = None
    viewpoint: NDArray | None = None  # sensor position used for fusion (world frame)
    viewpoint_estimated: bool | None = None


@dataclass(frozen=True, eq=False)
class StitchEdge:
    """One pairwise measurement between two scans and its fate in the graph."""

    source: str
    target: str
    kind: str  # "global" (FPFH + RANSAC + ICP) | "overlap" (found overlapping under the graph's poses)
    status: str  # "kept" | "rejected" | "failed" (the registration itself was not trusted)
    reason: str
    fitness: float
    inlier_rmse: float
    overlap: float
    T_target_source: Transform | None  # the pairwise measurement (file frames); None for "overlap" pairs
    information: NDArray | None = None
    residual_deg: float | None = None  # disagreement with the optimized graph
    residual: float | None = None
    final_fitness: float | None = None  # after the multi-view refinement, at the finest level
    final_rmse: float | None = None
    final_plane_rmse_ratio: float | None = None  # point-to-plane RMSE / inlier distance there

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in (
            "source", "target", "kind", "status", "reason", "fitness", "inlier_rmse", "overlap", "residual_deg", "residual",
            "final_fitness", "final_rmse", "final_plane_rmse_ratio",
        )}
        d["T_target_source"] = None if self.T_target_source is None else np.asarray(self.T_target_source).tolist()
        d["information"] = None if self.information is None else np.asarray(self.information).tolist()
        return jsonable(d)


@dataclass(frozen=True, eq=False)
class StitchResult:
    """Outcome of a stitch. ``poses`` holds ``T_world_scan`` (file units) for every placed scan;
    ``status`` is "ok" (every usable input placed), "partial" (some left out, see ``scans``) or
    "failed" (fewer than two scans could be placed together)."""

    status: str
    reason: str
    world: str | None
    poses: dict[str, Transform]
    scans: tuple[ScanReport, ...]
    edges: tuple[StitchEdge, ...]
    voxel_size: float
    finest_voxel: float
    multiview: MultiviewReport | None
    mesh: Mesh | None
    merged_points: NDArray | None
    merged_normals: NDArray | None
    timings: dict
    diagnostics: dict

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return jsonable({
            "status": self.status,
            "reason": self.reason,
            "world": self.world,
            "poses": {k: np.asarray(T).tolist() for k, T in self.poses.items()},
            "scans": [
                {
                    "name": s.name, "status": s.status, "reason": s.reason, "n_points": s.n_points, "spacing": s.spacing,
                    "T_world_scan": None if s.T_world_scan is None else np.asarray(s.T_world_scan).tolist(),
                    "viewpoint": None if s.viewpoint is None else np.asarray(s.viewpoint).tolist(),
                    "viewpoint_estimated": s.viewpoint_estimated,
                }
                for s in self.scans
            ],
            "edges": [e.to_dict() for e in self.edges],
            "voxel_size": self.voxel_size,
            "finest_voxel": self.finest_voxel,
            "multiview": None if self.multiview is None else asdict(self.multiview),
            "mesh": None if self.mesh is None else {
                "method": self.mesh.name, "vertices": len(self.mesh.vertices), "triangles": len(self.mesh.faces),
            },
            "merged_points": None if self.merged_points is None else len(self.merged_points),
            "timings": self.timings,
            "diagnostics": self.diagnostics,
        })


# ----------------------------------------------------------------------------- helpers
class _Components:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[max(ra, rb)] = min(ra, rb)
        return True


def _similarity(features: list[NDArray], *, sample: int = 800, seed: int = 0) -> NDArray[np.float64]:
    """Share of mutual nearest neighbours in FPFH space between every two scans (on a seeded
    subset of each scan's features, brute force): cheap, and overlapping pairs rank first. It only
    orders the registrations; it decides nothing."""
    rng = np.random.default_rng(seed)
    subs, sq = [], []
    for F in features:
        F = np.asarray(F, dtype=np.float64)
        if len(F) > sample:
            F = F[np.sort(rng.choice(len(F), size=sample, replace=False))]
        subs.append(F)
        sq.append(np.einsum("ij,ij->i", F, F))
    n = len(features)
    S = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            D = sq[i][:, None] + sq[j][None, :] - 2.0 * subs[i] @ subs[j].T
            ij, ji = np.argmin(D, axis=1), np.argmin(D, axis=0)
            mutual = int(np.sum(ji[ij] == np.arange(len(ij))))
            S[i, j] = S[j, i] = mutual / max(1, min(len(ij), len(ji)))
    return S


def _local(T_file: Transform, src: PreparedCloud, tgt: PreparedCloud) -> Transform:
    return translation(-tgt.origin) @ T_file @ translation(src.origin)


def _file(T_local: Transform, src: PreparedCloud, tgt: PreparedCloud) -> Transform:
    return translation(tgt.origin) @ T_local @ translation(-src.origin)


def _tree_poses(n: int, root: int, tree: list[tuple[int, int, Transform]]) -> dict[int, Transform]:
    """World poses (root = identity) from spanning-tree edges (s, t, T_ts)."""
    adj: dict[int, list[tuple[int, Transform]]] = {}
    for s, t, T in tree:
        adj.setdefault(t, []).append((s, T))  # T_world_s = T_world_t @ T_ts
        adj.setdefault(s, []).append((t, invert(T)))
    poses = {root: np.eye(4)}
    stack = [root]
    while stack:
        a = stack.pop()
        for b, T_ab in adj.get(a, []):
            if b not in poses:
                poses[b] = poses[a] @ T_ab
                stack.append(b)
    return poses


def _tree_path(tree: list[tuple[int, int, Transform]], a: int, b: int) -> list[int]:
    """Indices (into ``tree``) of the edges on the tree path between nodes a and b."""
    adj: dict[int, list[tuple[int, int]]] = {}
    for k, (s, t, _) in enumerate(tree):
        adj.setdefault(s, []).append((t, k))
        adj.setdefault(t, []).append((s, k))
    prev: dict[int, tuple[int, int] | None] = {a: None}
    stack = [a]
    while stack:
        u = stack.pop()
        for v, k in adj.get(u, []):
            if v not in prev:
                prev[v] = (u, k)
                stack.append(v)
    path, u = [], b
    while prev.get(u) is not None:
        u, k = prev[u]
        path.append(k)
    return path


class _Thin:
    """A seeded random subset of a level's points (what the figures are measured on)."""

    def __init__(self, points: NDArray) -> None:
        self.points = points


def _thinned(level, k: int) -> _Thin:
    pick = np.sort(np.random.default_rng(len(level)).choice(len(level), size=k, replace=False))
    return _Thin(level.points[pick])


def _content_key(P: NDArray) -> str:
    return hashlib.sha1(np.ascontiguousarray(P, dtype=np.float64).tobytes()).hexdigest()


def _unique_names(names: list[str]) -> list[str]:
    out, seen = [], {}
    for nm in names:
        base = nm
        k = seen.get(base, 0)
        seen[base] = k + 1
        out.append(base if k == 0 else f"{base}#{k + 1}")
    return out


# ----------------------------------------------------------------------------- main entry points
def stitch_files(
    paths: Sequence[str | os.PathLike], *, config: StitchConfig = StitchConfig(), seed: int = 0,
    on_progress: Progress | None = None,
) -> StitchResult:
    """Load the files (an unreadable one is reported and left out) and :func:`stitch` them.
    Scans are named by file name (the path as given when two share a name)."""
    say = on_progress or (lambda stage, frac, msg: None)
    if not paths:
        raise ParameterError("no scans given")
    # by file name; the path as given where different files share a name; "#2" for a repeated path
    base = [Path(p).name for p in paths]
    real = [os.path.realpath(p) for p in paths]
    names = [
        b if len({r for bb, r in zip(base, real) if bb == b}) == 1 else str(p) for b, p in zip(base, paths)
    ]
    names = _unique_names(names)
    clouds, skipped = [], []
    for k, (p, nm) in enumerate(zip(paths, names)):
        say("load", 0.05 * k / len(paths), f"reading {nm}")
        try:
            c = load_points(p)
        except InputError as exc:
            skipped.append(ScanReport(nm, "unreadable", exc.reason))
            continue
        clouds.append(replace(c, name=nm))
    return stitch(clouds, config=config, seed=seed, on_progress=on_progress, skipped=skipped, _order=names)


def stitch(
    clouds: Sequence[PointCloud | NDArray], *, names: Sequence[str] | None = None, config: StitchConfig = StitchConfig(),
    seed: int = 0, on_progress: Progress | None = None, viewpoints: dict[str, NDArray] | None = None,
    skipped: Sequence[ScanReport] = (), _order: Sequence[str] | None = None,
) -> StitchResult:
    """Stitch scans (PointClouds or (N, 3) arrays, same units) into one frame, the first scan's.

    ``viewpoints`` optionally gives a scan's sensor position (its own frame) by name; else the file's
    own (PCD VIEWPOINT) is used; without either the TSDF viewpoint is estimated from the normals and
    the result says so."""
    t_start = time.perf_counter()
    say = on_progress or (lambda stage, frac, msg: None)
    if not isinstance(config, StitchConfig):
        raise ParameterError("config must be a StitchConfig")
    if names is None:
        names = [getattr(c, "name", "") or f"scan{k}" for k, c in enumerate(clouds)]
    if len(names) != len(clouds):
        raise ParameterError(f"{len(names)} names for {len(clouds)} clouds")
    names = _unique_names(list(names))
    reports: dict[str, ScanReport] = {s.name: s for s in skipped}
    timings: dict[str, float] = {}
    warnings: list[str] = []

    # ---- prepare: validate, dedupe, measure
    say("preprocess", 0.05, f"preparing {len(clouds)} scans")
    prepared: list[PreparedCloud] = []
    seen: dict[str, str] = {}
    sensor: dict[str, NDArray] = {}  # sensor origins the files carry (PCD VIEWPOINT)
    for c, nm in zip(clouds, names):
        P = c.points if isinstance(c, PointCloud) else np.asarray(c, dtype=np.float64)
        if isinstance(c, PointCloud) and c.meta.get("viewpoint") is not None:
            sensor[nm] = np.asarray(c.meta["viewpoint"], dtype=np.float64)
        try:
            key = _content_key(P)
            if key in seen:
                reports[nm] = ScanReport(nm, "duplicate", f"same points as {seen[key]}: left out", len(P))
                continue
            p = prepare(P, config=config.align, name=nm)
        except InputError as exc:
            reports[nm] = ScanReport(nm, "unreadable", exc.reason, int(np.size(P) // 3))
            continue
        seen[key] = nm
        prepared.append(p)
    n = len(prepared)
    order = list(_order) if _order is not None else list(names)
    timings["preprocess_s"] = time.perf_counter() - t_start
    if n < 2:
        return _finish(
            "failed", f"only {n} usable scan(s): need at least two", None, prepared, reports, {}, [], None, None, None,
            None, float("nan"), float("nan"), timings, warnings, order, t_start,
        )

    acfg = config.align
    V = acfg.voxel_size or max(auto_voxel(p.points, target_points=acfg.target_points, spacing=p.spacing) for p in prepared)
    finest = min(V, max(1.5 * max(p.spacing for p in prepared), V / 4))
    # Pairwise edges only need the coarse pose (global stage + ICP at the global voxel, judged
    # there): the fine alignment is the joint multi-view ICP's job, over every overlapping pair at once.
    acfg = replace(acfg, voxel_size=float(V), levels=acfg.levels or (IcpLevel(voxel=float(V), max_iterations=20),),
                   hypotheses=min(acfg.hypotheses, config.pair_hypotheses),
                   agreeing_hypotheses=min(acfg.agreeing_hypotheses, config.pair_hypotheses))

    # ---- features and similarity
    t0 = time.perf_counter()
    feats = []
    for k, p in enumerate(prepared):
        say("features", 0.05 + 0.1 * k / n, f"FPFH {p.name}")
        feats.append(p.features(V, acfg.fpfh_radius_factor * V))
    S = _similarity(feats, seed=seed)
    timings["features_s"] = time.perf_counter() - t0

    # ---- pairwise global registration, most similar first, until connected; a cycle-consistent
    # spanning tree whose every edge is confirmed by ICP at the finest level
    t0 = time.perf_counter()
    results: dict[tuple[int, int], RegistrationResult] = {}
    local: dict[tuple[int, int], Transform] = {}
    rejected: dict[tuple[int, int], str] = {}  # permanent: failed cycles or the fine check
    confirmed_fine: set[tuple[int, int]] = set()
    ranked = [[j for j in np.argsort(-S[i], kind="stable") if j != i] for i in range(n)]
    attempts = [0] * n
    voxels = [V / 2]
    while voxels[-1] / 2 > finest * 1.01:
        voxels.append(voxels[-1] / 2)
    if voxels[-1] > finest * 1.01:
        voxels.append(finest)
    # the coarse edge is good to a fraction of the global voxel: confirm it directly at the finest level
    fine_levels = (IcpLevel(voxel=float(finest), max_iterations=15, max_source_points=1500),)
    tau = 2.0 * finest

    def register(i: int, j: int) -> None:
        key = (min(i, j), max(i, j))
        if key in results:
            return
        s, t = key
        say("pairs", 0.15 + 0.35 * min(1.0, len(results) / max(1, n * config.candidates_per_scan)),
            f"global registration {prepared[s].name} -> {prepared[t].name}")
        results[key] = r = align_prepared(prepared[s], prepared[t], config=acfg, seed=seed + 31 * s + t)
        local[key] = _local(r.T_target_source, prepared[s], prepared[t])
        attempts[s] += 1
        attempts[t] += 1

    def usable() -> set[tuple[int, int]]:
        return {k for k, r in results.items() if r.ok and k not in rejected}

    def components() -> _Components:
        cc = _Components(n)
        for k in usable():
            cc.union(*k)
        return cc

    def verify_fine(k: tuple[int, int]) -> str | None:
        """Refine an edge down to the finest level; None when its surfaces coincide there."""
        s, t = k
        src, tgt = [prepared[s].level(finest)], [prepared[t].level(finest)]
        icp = refine_levels(src, tgt, fine_levels, T_init=local[k], kernel=acfg.kernel)
        T = icp.T_target_source
        d, _ = nearest(tgt[-1].tree, apply(T, src[-1].points), tau)
        fit = float(np.isfinite(d).mean())
        pr = plane_rmse(src[-1], tgt[-1], T, tau)
        if fit < acfg.min_fitness or not pr <= acfg.max_plane_rmse_ratio * tau:
            return (
                f"not confirmed at the finest level (voxel {finest:.3g}): fitness {fit:.2f}, point-to-plane RMSE "
                f"{pr:.3g} = {pr / tau:.2f} of the inlier distance"
            )
        local[k] = T
        return None

    for i, j in sorted({(min(i, j), max(i, j)) for i in range(n) for j in ranked[i][: config.candidates_per_scan]},
                       key=lambda e: -S[e]):
        register(i, j)
    weight = lambda k: min(results[k].fitness, results[k].overlap)  # noqa: E731
    rot_gate, trans_gate = 3.0 * config.max_edge_rotation_deg, 3.0 * config.max_edge_translation_factor * finest
    while True:
        # connect: more global registrations between components, most similar pairs first
        cc = components()
        progress = True
        while progress and len({cc.find(i) for i in range(n)}) > 1:
            progress = False
            for i in range(n):
                if attempts[i] >= config.max_attempts_per_scan:
                    continue
                for j in ranked[i]:
                    key = (min(i, j), max(i, j))
                    if key not in results and cc.find(i) != cc.find(j):
                        register(i, j)
                        cc = components()
                        progress = True
                        break
        # maximum spanning tree, then reject the tree edge that most cycles contradict
        loop_rejected: dict[tuple[int, int], str] = {}
        while True:
            cc = _Components(n)
            tree, non_tree = [], []
            for k in sorted(usable(), key=lambda k: (-weight(k), k)):
                (tree if cc.union(*k) else non_tree).append(k)
            tedges = [(s, t, local[(s, t)]) for s, t in tree]
            poses_all: dict[int, Transform] = {}
            for i in range(n):
                if i not in poses_all:
                    poses_all.update(_tree_poses(n, i, tedges))
            blame = {k: 0 for k in tree}
            support = {k: 0 for k in tree}
            loop_rejected = {}
            node_list = [poses_all[i] for i in range(n)]
            for k in non_tree:
                rot, tr = edge_residual(node_list, GraphEdge(k[0], k[1], local[k], np.eye(6), True))
                path = [tree[m] for m in _tree_path(tedges, *k)]
                bad = rot > rot_gate or tr > trans_gate
                for m in path:
                    (blame if bad else support)[m] += 1
                if bad:
                    loop_rejected[k] = f"disagrees with the spanning tree by {rot:.2f} deg / {tr:.3g}"
            worst = max(tree, key=lambda k: (blame[k] - support[k], k), default=None)
            if worst is not None and blame[worst] > support[worst]:
                rejected[worst] = f"inconsistent with {blame[worst]} cycle(s) of the graph (supported by {support[worst]})"
                continue
            break
        # every tree edge must hold at the finest level
        newly = False
        for k in tree:
            if k in confirmed_fine:
                continue
            say("graph", 0.5, f"checking {prepared[k[0]].name} -> {prepared[k[1]].name} at the finest level")
            why = verify_fine(k)
            if why is None:
                confirmed_fine.add(k)
            else:
                rejected[k] = why
                newly = True
        if not newly:
            break
    rejected.update(loop_rejected)
    good = usable()  # trusted and consistent: the pose graph's edges
    timings["pairs_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # the component that holds the first usable input scan, else the largest one
    first_idx = 0
    comp_of = {i: cc.find(i) for i in range(n)}
    sizes = {c: sum(1 for i in range(n) if comp_of[i] == c) for c in set(comp_of.values())}
    main = comp_of[first_idx] if sizes[comp_of[first_idx]] > 1 else max(sizes, key=lambda c: (sizes[c], -c))
    placed = [i for i in range(n) if comp_of[i] == main]
    root = placed[0]
    if sizes[main] < 2:
        timings["graph_s"] = time.perf_counter() - t0
        return _finish(
            "failed", "no two scans could be registered with confidence", None, prepared, reports, {}, _edges_out(
                prepared, results, set(), rejected, {}, {}, {}, 1.0
            ), None, None, None, None, V, finest, timings, warnings, order, t_start, results=results, rejected=rejected,
        )
    if root != 0:
        warnings.append(f"the first scan {prepared[0].name} connects to no other scan: the world frame is {prepared[root].name}'s")
    tree_p = _tree_poses(n, root, [(s, t, local[(s, t)]) for s, t in tree if s in placed])
    poses = {i: tree_p[i] for i in placed}
    timings["graph_s"] = time.perf_counter() - t0

    # ---- pose graph over the trusted pairwise edges (tree edges refined to the finest level)
    t0 = time.perf_counter()
    say("optimize", 0.6, "pose graph optimization")
    unconfirmed: list[int] = []
    idx = {i: m for m, i in enumerate(placed)}
    coarse = {i: prepared[i].level(V, denoise=True) for i in placed}
    tau_c = 2.0 * V
    graph_keys = [k for k in sorted(good) if k[0] in idx and k[1] in idx and k not in rejected]
    tree_set = set(tree)
    info = {k: information(coarse[k[0]], coarse[k[1]], local[k], tau_c) for k in graph_keys}
    trans_lim = config.max_edge_translation_factor * finest
    node_poses = [poses[i] for i in placed]
    for _ in range(3):
        gedges = [GraphEdge(idx[s], idx[t], local[(s, t)], info[(s, t)], (s, t) not in tree_set) for s, t in graph_keys]
        node_poses, kept = optimize([poses[i] for i in placed], gedges, reference=idx[root], distance=tau_c,
                                    prune_threshold=config.edge_prune_threshold)
        again = False
        for k, e, kp in zip(graph_keys, gedges, kept):
            rot, tr = edge_residual(node_poses, e)
            if not kp:
                rejected[k] = f"pruned by the pose graph (line process), residual {rot:.2f} deg / {tr:.3g}"
                again = True
            elif rot > config.max_edge_rotation_deg or tr > trans_lim:
                rejected[k] = f"disagrees with the optimized graph by {rot:.2f} deg / {tr:.3g}"
                again = True
        graph_keys = [k for k in graph_keys if k not in rejected]
        if not again:
            break
    poses = {i: node_poses[idx[i]] for i in placed}
    timings["optimize_s"] = time.perf_counter() - t0

    # ---- joint multi-view ICP, coarse to fine, over every pair that overlaps under the graph's poses
    t0 = time.perf_counter()
    overlap: dict[tuple[int, int], float] = {}
    for a in range(len(placed)):
        for b in range(a + 1, len(placed)):
            s, t = placed[a], placed[b]
            T_ts = invert(poses[t]) @ poses[s]
            d, _ = nearest(coarse[t].tree, apply(T_ts, coarse[s].points), V)
            ov = float(np.isfinite(d).mean())
            if ov >= config.min_pair_overlap or (s, t) in graph_keys:
                overlap[(s, t)] = ov
    mv_keys = sorted(overlap)
    mv = None
    fine = {i: prepared[i].level(finest) for i in placed}
    if config.multiview_iterations > 0 and mv_keys:
        pairs = [(idx[s], idx[t]) for s, t in mv_keys]
        new = [poses[i] for i in placed]
        mv_reports = []
        for k, v in enumerate(voxels):
            say("multiview", 0.7 + 0.08 * k / len(voxels), f"joint ICP over {len(pairs)} overlapping pairs at voxel {v:.4g}")
            lv = [prepared[i].level(v) for i in placed]
            new, rep = multiview_refine(
                lv, new, pairs, reference=idx[root], distance=2.0 * v,
                iterations=config.multiview_iterations if k == len(voxels) - 1 else min(5, config.multiview_iterations),
                kernel=acfg.kernel,
            )
            mv_reports.append(rep)
        mv = mv_reports[-1]
        log.debug("multiview levels: %s", mv_reports)
        poses = {i: new[idx[i]] for i in placed}
    timings["multiview_s"] = time.perf_counter() - t0

    # ---- final figures per pair at the finest level; a scan that no pair confirms is left out
    final = {}
    confirmed: set[int] = set()
    thin = {i: fine[i] if len(fine[i]) <= 3000 else _thinned(fine[i], 3000) for i in placed}
    for k in sorted(set(results) | set(mv_keys)):
        s, t = k
        if s in poses and t in poses:
            T_ts = invert(poses[t]) @ poses[s]
            d, _ = nearest(fine[t].tree, apply(T_ts, thin[s].points), tau)
            ok = np.isfinite(d)
            fit = float(ok.mean())
            rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("inf")
            pr = plane_rmse(thin[s], fine[t], T_ts, tau)
            res_ = edge_residual([poses.get(i, np.eye(4)) for i in range(n)], GraphEdge(s, t, local[k], np.eye(6), True)) \
                if k in local else (None, None)
            final[k] = (fit, rmse, pr, res_)
            if k in overlap and fit >= acfg.min_fitness and pr <= acfg.max_plane_rmse_ratio * tau:
                confirmed.update(k)
    for i in list(placed):
        if i != root and i not in confirmed:
            placed.remove(i)
            poses.pop(i)
            unconfirmed.append(i)
    edges = _edges_out(prepared, results, set(graph_keys), rejected, overlap, info, final, tau)

    # ---- fusion and merged cloud
    mesh = merged = merged_n = None
    views: dict[int, tuple[NDArray, bool]] = {}
    t0 = time.perf_counter()
    world_pts, world_nrm, vlist = [], [], []
    from .fusion import estimate_viewpoint, known_viewpoint, merge, poisson_fuse, tsdf_fuse

    for k, i in enumerate(placed):
        say("fusion", 0.78 + 0.1 * k / len(placed), f"posing {prepared[i].name}")
        p = prepared[i]
        Pw = apply(poses[i], p.points)
        # full-resolution normals: each point takes the normal of its nearest finest-level point
        _, j = nearest(fine[i].tree, p.points)
        Nw = rotate(poses[i], fine[i].normals[j])
        vp = (viewpoints or {}).get(p.name, sensor.get(p.name))
        if vp is not None:
            view = known_viewpoint(Pw, apply(poses[i], np.asarray(vp, dtype=np.float64)[None] - p.origin)[0])
        else:
            view = estimate_viewpoint(apply(poses[i], fine[i].points), rotate(poses[i], fine[i].normals))
            if view.agreement < 0.6 and config.fusion == "tsdf":
                warnings.append(
                    f"{p.name} does not look like a single view ({100 * view.agreement:.0f}% of its normals face one "
                    "direction): its TSDF depth image keeps only the side facing the estimated viewpoint"
                )
        flip = np.einsum("ij,ij->i", Nw, view.origin - Pw) < 0
        Nw[flip] *= -1.0
        world_pts.append(Pw)
        world_nrm.append(Nw)
        vlist.append(view)
        views[i] = (view.origin, view.estimated)
    merge_voxel = config.merge_voxel or float(np.median([p.spacing for p in prepared]))
    fusion_voxel = config.fusion_voxel or 2.0 * float(np.median([prepared[i].spacing for i in placed]))
    o_root = prepared[root].origin
    merged, merged_n = merge(world_pts, world_nrm, merge_voxel)
    merged = merged + o_root
    timings["merge_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if config.fusion == "tsdf":
        say("fusion", 0.9, f"TSDF integration of {len(placed)} depth images, voxel {fusion_voxel:.4g}")
        pix = [prepared[i].spacing for i in placed]
        mesh, images, used = tsdf_fuse(world_pts, vlist, voxel=fusion_voxel, pixel=float(np.median(pix)))
        if used > 1.01 * fusion_voxel:
            warnings.append(f"TSDF voxel raised from {fusion_voxel:.4g} to {used:.4g} to bound the volume's memory")
        fusion_voxel = used
        est = [prepared[i].name for i, v in zip(placed, vlist) if v.estimated]
        if est:
            warnings.append(f"no sensor origin in {len(est)} scan(s): TSDF viewpoints estimated from their normals")
    elif config.fusion == "poisson":
        say("fusion", 0.9, f"screened Poisson on {len(merged)} points")
        mesh = poisson_fuse(merged - o_root, merged_n, voxel=fusion_voxel)
    if mesh is not None:
        mesh = Mesh(mesh.vertices + o_root, mesh.faces, mesh.name)
    timings["fusion_s"] = time.perf_counter() - t0
    for i in placed:
        poses[i] = _file(poses[i], prepared[i], prepared[root])
    views_world = {i: (views[i][0] + o_root, views[i][1]) for i in views}

    unplaced = [i for i in range(n) if i not in poses]
    status = "ok" if not unplaced and not any(r.status in ("unreadable",) for r in reports.values()) else "partial"
    reason = f"{len(placed)} scans placed in {prepared[root].name}'s frame with {len(graph_keys)} consistent edges"
    left = [prepared[i].name for i in unplaced] + [s.name for s in reports.values() if s.status == "unreadable"]
    if left:
        reason += f"; left out: {', '.join(left)}"
    return _finish(
        status, reason, prepared[root].name, prepared, reports, poses, edges, mv, mesh, merged, merged_n, V, finest,
        timings, warnings, order, t_start, results=results, views=views_world, placed=placed, S=S,
        unconfirmed=unconfirmed, rejected=rejected,
    )


def _edges_out(prepared, results, kept, rejected, overlap, info, final, tau) -> list[StitchEdge]:
    """Every measured pair (global registrations) and every pair the joint ICP used, with its fate
    and its figures at the finest level after refinement."""
    out = []
    for k in sorted(set(results) | set(overlap)):
        s, t = k
        r = results.get(k)
        fit, rmse, pr, (rd, rt) = final.get(k, (None, None, None, (None, None)))
        if r is None:
            kind, status = "overlap", "kept"
            reason = f"overlaps {overlap[k]:.2f} under the graph's poses: refined jointly"
            fitness, inl, ov, T = fit, rmse, overlap[k], None
        else:
            kind = "global"
            fitness, inl, ov, T = r.fitness, r.inlier_rmse, r.overlap, r.T_target_source
            if not r.ok:
                status, reason = "failed", r.reason
            elif k in rejected:
                status, reason = "rejected", rejected[k]
            elif k in kept:
                status, reason = "kept", r.reason
            else:
                status, reason = "rejected", "outside the placed group"
        out.append(StitchEdge(
            prepared[s].name, prepared[t].name, kind, status, reason, fitness, inl, ov, T, info.get(k), rd, rt,
            fit, rmse, None if pr is None else pr / tau,
        ))
    return out


def _finish(
    status, reason, world, prepared, reports, poses, edges, mv, mesh, merged, merged_n, V, finest, timings, warnings,
    order, t_start, *, results=None, views=None, placed=(), S=None, unconfirmed=(), rejected=None,
) -> StitchResult:
    views = views or {}
    by_name = {}
    for i, p in enumerate(prepared):
        if i in poses:
            vp = views.get(i)
            by_name[p.name] = ScanReport(
                p.name, "placed", "placed", p.n_input, p.spacing, poses[i], None if vp is None else vp[0],
                None if vp is None else vp[1],
            )
        else:
            tried = [(k, r) for k, r in (results or {}).items() if i in k]
            other = lambda k: prepared[k[1] if k[0] == i else k[0]].name  # noqa: E731
            if i in unconfirmed:
                why = (
                    "placed by the graph, but no overlapping scan confirms it at the finest level "
                    "(enough overlap with surfaces that coincide): left out"
                )
            elif tried:
                why = f"no trusted overlap with any other scan ({len(tried)} pair(s) tried"
                dropped = [(k, r) for k, r in tried if r.ok and k in (rejected or {})]
                if dropped:
                    k, _ = dropped[0]
                    why += f"; coarse match with {other(k)} rejected: {rejected[k]}"
                failed = [(k, r) for k, r in tried if not r.ok]
                if failed:
                    k, r = max(failed, key=lambda kr: kr[1].fitness)
                    why += f"; best failed: {other(k)}, fitness {r.fitness:.2f}: {r.reason}"
                if any(r.ok and k not in (rejected or {}) for k, r in tried):
                    why += "; it matches only scans outside the main group"
                why += ")"
            else:
                why = "not registered"
            by_name[p.name] = ScanReport(p.name, "unplaced", why, p.n_input, p.spacing)
    by_name.update({k: v for k, v in reports.items()})
    scans = tuple(by_name[nm] for nm in order if nm in by_name) + tuple(
        v for k, v in by_name.items() if k not in set(order)
    )
    timings = dict(timings)
    timings["total_s"] = time.perf_counter() - t_start
    names_out = {prepared[i].name: T for i, T in poses.items()}
    diagnostics = {"warnings": warnings}
    if S is not None:
        diagnostics["similarity"] = {prepared[i].name: {prepared[j].name: float(S[i, j]) for j in range(len(prepared)) if j != i}
                                     for i in range(len(prepared))}
    return StitchResult(
        status, reason, world, names_out, scans, tuple(edges), float(V), float(finest), mv, mesh, merged, merged_n,
        timings, diagnostics,
    )


__all__ = ["ScanReport", "StitchEdge", "StitchResult", "stitch", "stitch_files"]
