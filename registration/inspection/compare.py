"""Compare two epochs of a surface without a CAD: :func:`compare` aligns them if asked (the registration
ScanQC has, or ICP on the areas that did not change), computes C2C, C2M or M3C2 distances with parameters
from the data where none are given, checks that the epochs overlap at all, and groups the significant
change into regions."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import InputError, ParameterError, Problem
from scanqc.registration.geometry import Mesh, PointCloud
from scanqc.registration.inspection import m3c2
from scanqc.registration.inspection.comparison import MIN_OVERLAP, ChangeRegion, CompareConfig, Comparison

Progress = Callable[[str, float, str], None]
STABLE_ROUNDS = 4


def _quiet(stage: str, fraction: float, message: str) -> None:
    pass


def _points(epoch, what: str) -> NDArray[np.float64]:
    P = epoch.vertices if isinstance(epoch, Mesh) else epoch.points if isinstance(epoch, PointCloud) else epoch
    P = np.ascontiguousarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise InputError(f"the {what} epoch needs at least 3 points (got shape {P.shape})")
    if not np.all(np.isfinite(P)):
        raise InputError(f"the {what} epoch has non-finite coordinates")
    return P


def compare(
    reference,
    compared,
    *,
    config: CompareConfig | None = None,
    core_points: NDArray | None = None,
    seed: int = 0,
    on_progress: Progress | None = None,
) -> Comparison:
    """Distances from ``reference`` (PointCloud, Mesh or (N, 3)) to ``compared``, in the reference's frame:
    C2C and C2M per compared point, M3C2 per core point. ``failed`` with a reason when the alignment asked
    for cannot be trusted or the epochs do not overlap."""
    progress = on_progress or _quiet
    config = config or CompareConfig()
    t0 = time.perf_counter()
    R, C = _points(reference, "reference"), _points(compared, "compared")
    if config.method == "c2m" and not isinstance(reference, Mesh):
        raise ParameterError("method c2m needs a mesh as the reference (C2C or M3C2 compare two clouds)")
    if core_points is not None and config.method != "m3c2":
        raise ParameterError("core points are M3C2's; C2C and C2M measure every compared point")
    given = config.projection_scale and config.normal_scales and config.max_depth
    on_grids = config.method == "m3c2" and bool(given) and config.align == "none"  # (aligning uses the spacings)
    params = {"suggested": []} if on_grids else _spacings(R, C, rough=config.method == "m3c2" and not given)
    progress("align", 0.02, f"aligning the epochs ({config.align})")
    T, alignment, failed = _align(reference, C, R, config, seed, params)
    if failed is not None:
        return Comparison("failed", config.method, failed.message, params, problems=(failed,), alignment=alignment)
    Cm = C if np.array_equal(T, np.eye(4)) else (C @ T[:3, :3].T + T[:3, 3])
    t1 = time.perf_counter()
    if config.method == "m3c2":
        out = _m3c2(R, Cm, core_points, config, params, progress)
    else:
        out = _pointwise(reference, R, Cm, config, params, progress)
    timings = {"align_s": t1 - t0, "distances_s": time.perf_counter() - t1}
    return _finish(out, config, params, T, alignment, timings, progress)


def _spacings(R: NDArray, C: NDArray, *, rough: bool) -> dict:
    """The epochs' point spacings (and, for M3C2's suggestions, the reference's roughness). M3C2 with every
    scale given and no alignment measures them later, on its grids (:func:`.m3c2.epoch_grids`)."""
    from scanqc.registration.cloud.preprocess import measure_spacing, roughness

    out = {
        "spacing_reference": measure_spacing(R),
        "spacing_compared": measure_spacing(C),
        "suggested": [],
    }
    if rough:
        out["roughness_reference"] = roughness(R)
    return out


def _align(reference, C: NDArray, R: NDArray, config: CompareConfig, seed: int, params: dict):
    """(T_reference_compared, what the alignment did, a Problem when it cannot be trusted)."""
    if config.align == "none":
        return np.eye(4), None, None
    from scanqc.registration.pairwise.pipeline import align

    target = reference if isinstance(reference, Mesh) else PointCloud(R, name="reference")
    res = align(PointCloud(C, name="compared"), target, seed=seed)
    if not res.ok:
        why = res.problems[0] if res.problems else Problem("alignment_failed", res.reason)
        return np.eye(4), {"method": config.align, "reason": res.reason}, why
    T, rms, share = np.asarray(res.T_target_source), float(res.inlier_rmse), 1.0
    if config.align == "stable":
        T, rms, share = _stable(target, R, C, T, seed, params)
    info = {"method": config.align, "rms": rms, "fitness": float(res.fitness), "stable_share": share}
    return T, info, None


def _stable(target, R: NDArray, C: NDArray, T: NDArray, seed: int, params: dict):
    """ICP again on the compared points that did not move (a C2C distance within three robust spreads of
    the noise, and at least the two clouds' spacing), until that set settles: the areas that changed no
    longer pull the fit. Returns (T, the stable points' rms, their share)."""
    from scanqc.registration.cloud.neighbors import Tree
    from scanqc.registration.inspection.c2c import nearest_distances
    from scanqc.registration.pairwise.pipeline import align

    tree, rms, share, keep = Tree(R), float("nan"), 1.0, None
    floor = 2.0 * max(params["spacing_reference"], params["spacing_compared"])
    for _ in range(STABLE_ROUNDS):
        d, _ = nearest_distances(tree, C @ T[:3, :3].T + T[:3, 3])
        gate = max(3.0 * 1.4826 * float(np.nanmedian(d)), floor)
        stable = np.nan_to_num(d, nan=np.inf) <= gate
        if keep is not None and np.array_equal(stable, keep):
            break
        keep, share = stable, float(stable.mean())
        if stable.sum() < 50:
            break
        res = align(PointCloud(C[stable], name="stable"), target, seed=seed, T_init=T)
        if not res.ok:
            break
        T, rms = np.asarray(res.T_target_source), float(res.inlier_rmse)
    return T, rms, share


def _pointwise(reference, R: NDArray, C: NDArray, config: CompareConfig, params: dict, progress) -> dict:
    """C2C or C2M distances of every compared point, and whether the epochs overlap."""
    gate = config.max_distance or 10.0 * max(params["spacing_reference"], params["spacing_compared"])
    if config.method == "c2m":
        from scanqc.registration.inspection.deviation import Surface

        progress("distances", 0.1, f"C2M: signed distances of {len(C):,} points to the reference mesh")
        d = np.asarray(Surface(reference).signed_distance(C, closest=False).signed, dtype=np.float64)
        if config.max_distance is not None:
            d = np.where(np.abs(d) <= config.max_distance, d, np.nan)
    else:
        from scanqc.registration.inspection.c2c import cloud_to_cloud

        progress("distances", 0.1, f"C2C: nearest-neighbour distances of {len(C):,} points")
        d = cloud_to_cloud(
            R,
            C,
            max_distance=config.max_distance,
            local_model=config.local_model,
            neighbours=config.neighbours,
            spacing=params["spacing_reference"],
        )
    near = float(np.mean(np.abs(np.nan_to_num(d, nan=np.inf)) <= gate))
    params.update({"max_distance": config.max_distance, "overlap_gate": gate, "overlap": near})
    params.update({"local_model": config.local_model, "threshold": config.threshold})
    sig = None if config.threshold is None else np.abs(np.nan_to_num(d)) > config.threshold
    return {
        "points": C,
        "distance": d,
        "significant": sig,
        "overlap": near,
        "unit_area": params["spacing_compared"] ** 2,
    }


def _m3c2(R: NDArray, C: NDArray, core: NDArray | None, config: CompareConfig, params: dict, progress):
    """Core points, normals and the cylinder statistics, with every scale used (given or suggested) in params."""
    grids = None
    if "spacing_reference" not in params:  # every scale given: the spacings are measured on the search grids
        grids = m3c2.epoch_grids(R, C, float(config.projection_scale or 0.0))
        params["spacing_reference"], params["spacing_compared"] = grids[2]
    s = m3c2.suggest(params["spacing_reference"], params.get("roughness_reference", float("nan")))
    chosen: dict[str, Any] = {
        "projection_scale": config.projection_scale,
        "normal_scales": config.normal_scales or None,
        "max_depth": config.max_depth,
        "core_spacing": config.core_spacing if core is None else None,
    }
    for k, v in chosen.items():
        if v is None and not (k == "core_spacing" and core is not None):
            chosen[k] = s[k]
            params["suggested"].append(k)
    _sane(chosen, params, R)
    if core is None:
        core = R[m3c2.thin(R, chosen["core_spacing"])]
    core = _points(core, "core points'")
    progress("normals", 0.15, f"M3C2: normals at {len(core):,} core points")
    spacings = (params["spacing_reference"], params["spacing_compared"])
    grids = grids or m3c2.epoch_grids(R, C, chosen["projection_scale"], spacings)
    order, own = m3c2.spatial_order(grids[0], core)
    Cs = own.points if own is not None else np.ascontiguousarray(core[order])
    spacing = chosen["core_spacing"] or (_spacing_of(core, grid=own) if own is not None else None)
    del own
    N, scale_used, _ = m3c2.core_normals(R, Cs, chosen["normal_scales"], config.orientation, grids[0])
    progress("distances", 0.45, "M3C2: both epochs' cylinders")
    out = m3c2.distances(
        R,
        C,
        Cs,
        N,
        projection_scale=chosen["projection_scale"],
        max_depth=chosen["max_depth"],
        median=config.statistic == "median",
        registration_error=config.registration_error or 0.0,
        grids=grids,
    )
    out.update(normals=N, scale_used=scale_used)
    cell = grids[0].h
    del grids, Cs, N, scale_used  # (the grids and sorted copies freed before the arrays are put back in order)
    out = m3c2.unsorted(out, order)
    N, scale_used = out.pop("normals"), out.pop("scale_used")
    reg = config.registration_error
    if reg is None:  # from the data: what the noise does not explain, over the whole surface (said)
        reg = m3c2.estimate_registration_error(out)
        out.update(m3c2.level_of_detection(out, reg))
        params["suggested"].append("registration_error")
    params["registration_error"] = reg
    params.update(chosen, normal_scales=list(chosen["normal_scales"]), n_core=len(core))
    params.update({"statistic": config.statistic, "orientation": config.orientation})
    seen = out["n1"] > 0
    params["overlap"] = float(np.mean(out["n2"][seen] > 0)) if seen.any() else 0.0
    if len(chosen["normal_scales"]) > 1:
        params["normal_scale_chosen"] = {f"{d:g}": int(np.sum(scale_used == d)) for d in chosen["normal_scales"]}
    # the core points' spacing: measured above on their grid in the reference's table, or (some core points in
    # no cell of it) on a grid of their own, and then only if there are regions
    area = spacing**2 if spacing else (lambda: _spacing_of(core, cell) ** 2)
    out.update(points=core, normals=N, overlap=params["overlap"], unit_area=area)
    return out


MOST_IN_NEIGHBOURHOOD = 200_000  # points a cylinder or a normal's ball may hold on a surface: beyond, a typo


def _sane(chosen: dict, params: dict, R: NDArray) -> None:
    """Refuse scales no comparison means: a cylinder or ball holding hundreds of thousands of points each
    (every core point would scan most of the cloud), a depth beyond the reference's extent."""
    from scanqc.registration.cloud.neighbors import bounds

    lo, hi = bounds(R)
    diag = float(np.linalg.norm(hi - lo))
    s = params["spacing_reference"]
    for name, d in (("projection_scale", chosen["projection_scale"]), ("normal_scale", max(chosen["normal_scales"]))):
        held = np.pi * (0.5 * d / s) ** 2
        if held > MOST_IN_NEIGHBOURHOOD:
            raise ParameterError(
                f"{name} {d:g} would hold some {held:,.0f} points of the reference (spacing {s:.3g}) in each "
                f"neighbourhood: at most {MOST_IN_NEIGHBOURHOOD:,}; a scale in the cloud's unit?"
            )
    if chosen["max_depth"] > diag:
        raise ParameterError(f"max_depth {chosen['max_depth']:g} is beyond the reference's extent ({diag:.4g})")


def _spacing_of(P: NDArray, cell: float = 0.0, grid=None) -> float:
    """The core points' spacing (the area a region's row stands for), on their ``grid`` or on a grid of
    ``cell``: M3C2's, whose cells hold a few tens of core points."""
    from scanqc.registration.cloud.preprocess import measure_spacing
    from scanqc.registration.kernels.cells import CellGrid

    if len(P) < 2:
        return 1.0
    if grid is None:
        try:
            grid = CellGrid(P, cell)
        except ValueError:  # (a cell too small for the core points' extent: the sweep)
            grid = None
    return measure_spacing(P, sample=1000, grid=grid)


def _finish(out: dict, config, params, T, alignment, timings, progress) -> Comparison:
    """The result, or ``failed`` (no distances) where the epochs do not overlap."""
    if out["overlap"] < MIN_OVERLAP:
        msg = (
            f"the epochs do not overlap: {100 * out['overlap']:.1f} % of the "
            f"{'core points' if config.method == 'm3c2' else 'compared points'} have the other epoch near "
            f"(at least {100 * MIN_OVERLAP:.0f} % needed); no distances"
        )
        p = Problem("no_overlap", msg, {"overlap": out["overlap"]})
        return Comparison("failed", config.method, msg, params, problems=(p,), alignment=alignment, timings=timings)
    progress("regions", 0.9, "grouping the significant change into regions")
    regions = _regions(out["points"], out["distance"], out.get("significant"), out["unit_area"], config)
    arrays = {k: out.get(k) for k in ("lod", "significant", "n1", "n2", "s1", "s2", "normals")}
    reason = f"{config.method.upper()} distances of {int(np.isfinite(out['distance']).sum()):,} points"
    return Comparison(
        status="ok",
        method=config.method,
        reason=reason,
        parameters=params,
        points=out["points"],
        distance=out["distance"],
        **arrays,  # type: ignore[arg-type]
        regions=regions,
        T_reference_compared=T,
        alignment=alignment,
        timings=timings,
    )


def _regions(P: NDArray, d: NDArray, sig, unit_area, config: CompareConfig) -> tuple[ChangeRegion, ...]:
    """Significant rows grouped by proximity (two row spacings), at least ``region_min_points`` each, the
    largest area first; their area is their count times the area a row stands for."""
    if sig is None or not sig.any():
        return ()
    unit_area = unit_area() if callable(unit_area) else unit_area
    from scanqc.registration.kernels.cluster import radius_groups

    idx = np.flatnonzero(sig)
    n, lab = radius_groups(P[idx], 2.0 * np.sqrt(unit_area))
    counts = np.bincount(lab, minlength=n)
    rows = idx[np.argsort(lab, kind="stable")]  # each group's rows together, in order
    starts = np.cumsum(counts) - counts
    D, Q = d[rows], P[rows]
    mean, centre = np.add.reduceat(D, starts) / counts, np.add.reduceat(Q, starts, axis=0) / counts[:, None]
    size = np.maximum.reduceat(Q, starts, axis=0) - np.minimum.reduceat(Q, starts, axis=0)
    top = np.abs(D) == np.repeat(np.maximum.reduceat(np.abs(D), starts), counts)
    hit = np.flatnonzero(top)
    first = hit[np.unique(np.repeat(np.arange(n), counts)[hit], return_index=True)[1]]  # each group's first largest
    found = [
        (int(counts[c]), float(mean[c]), float(D[first[c]]), tuple(centre[c].tolist()), tuple(size[c].tolist()))
        for c in np.flatnonzero(counts >= config.region_min_points)
    ]
    found.sort(key=lambda f: -f[0])
    return tuple(
        ChangeRegion(f"R{i + 1}", n, n * unit_area, mean, mx, ctr, size)
        for i, (n, mean, mx, ctr, size) in enumerate(found[:50])
    )
