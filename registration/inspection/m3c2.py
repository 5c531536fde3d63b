"""M3C2 (Lague, Brodu and Leroux 2013), as CloudCompare and py4dgeo define it: at each core point a normal
from the reference's points within the normal scale (several scales: the most planar), a cylinder of the
projection scale's diameter along it up to ``max_depth`` each side, the distance between the two epochs'
mean (or median) positions along it, their spreads and counts, and the level of detection
``LoD95 = 1.96 * (sqrt(s1^2 / n1 + s2^2 / n2) + registration error)``: a change is significant where
|distance| > LoD95. A core point with fewer than two points of an epoch has no spread, so no LoD, and is
not significant."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.errors import ParameterError

Z95 = 1.96
TARGET_IN_CYLINDER = 30  # points a suggested projection cylinder holds on a surface (Lague: at least ~30)
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


def thin(points: NDArray, spacing: float) -> NDArray[np.int64]:
    """Indices of a subset with at most one point per cube of side ``spacing`` (each cube's first point, in
    input order): core points at a spacing, as CloudCompare's spatial subsampling."""
    from scanqc.registration.kernels.cells import BITS

    lo = points.min(axis=0)
    u = np.floor((points - lo) / spacing)  # (tested as floats: past int64 a cast wraps to negative)
    if not u.max(initial=0.0) < 1 << BITS:
        raise ParameterError(f"core_spacing {spacing:g} is too small for the cloud's extent")
    c = u.astype(np.int64)
    key = (c[:, 0] << (2 * BITS)) | (c[:, 1] << BITS) | c[:, 2]
    return np.sort(np.unique(key, return_index=True)[1])


def suggest(spacing: float, roughness: float) -> dict:
    """Scales from the reference's point spacing and roughness: a projection cylinder holding about
    ``TARGET_IN_CYLINDER`` points, a normal diameter twice it (and at least 20 roughnesses: Lague's rule, so
    that noise does not tilt the normal), a half-length of 2.5 diameters (and at least 10 roughnesses), core
    points every half cylinder."""
    d = 2.0 * spacing * np.sqrt(TARGET_IN_CYLINDER / np.pi)
    rough = roughness if np.isfinite(roughness) else 0.0
    D = max(2.0 * d, 20.0 * rough)
    return {
        "projection_scale": d,
        "normal_scales": (D,),
        "max_depth": max(2.5 * d, 10.0 * rough),
        "core_spacing": d / 2,
    }


def _grid(points: NDArray, cell: float, what: str):
    from scanqc.registration.kernels.cylinder import CellGrid

    try:
        return CellGrid(points, cell, octants=True)
    except ValueError as exc:
        raise ParameterError(f"{what}: {exc}") from None


def core_normals(
    reference: NDArray, core: NDArray, scales, orientation: str, grid=None
) -> tuple[NDArray, NDArray, NDArray]:
    """(normals, the diameter chosen at each core point, points in its ball), oriented toward ``orientation``
    (an axis, "up" = +z, or "outward": away from the reference's centroid). ``grid``: the reference's grid
    to search, if its cells are one to four times the largest radius (one of its own otherwise: coarser
    cells would test hundreds of points a small ball)."""
    from scanqc.registration.kernels.cylinder import normals

    radii = sorted(0.5 * float(s) for s in scales)
    if grid is None or not radii[-1] <= grid.h <= 4.0 * radii[-1]:
        grid = _grid(reference, radii[-1], "normal_scale")
    N, which, used = normals(grid, core, radii)
    if orientation == "outward":
        _outward(core, N, reference.mean(axis=0))
    else:
        N[N @ np.asarray(AXES.get(orientation, (0, 0, 1)), float) < 0] *= -1.0
    chosen = np.where(which >= 0, 2.0 * np.asarray(radii)[np.maximum(which, 0)], np.nan)
    return N, chosen, used


def _outward(core: NDArray, N: NDArray, centre: NDArray, k: int = 8) -> None:
    """Normals made consistent over the surface and pointing away from ``centre``: each normal is first
    turned away from it, then, from the core point farthest from it (where that rule is surest), its
    orientation is carried to its neighbours along the surface (:func:`..kernels.cylinder.propagate`); a
    normal nearly tangent to the direction from the centre no longer flips at random."""
    from scanqc.registration.cloud.neighbors import Tree
    from scanqc.registration.kernels.cylinder import propagate

    away = core - centre
    N[np.einsum("ij,ij->i", N, away) < 0] *= -1.0
    if len(core) <= k:
        return
    _, nbr = Tree(core).squared(core, k + 1, exact=False)
    order = np.argsort(-np.einsum("ij,ij->i", away, away))
    propagate(np.ascontiguousarray(core), N, np.ascontiguousarray(nbr[:, 1:], dtype=np.int64), order)


def cylinder_cell(radius: float, spacing: float) -> float:
    """The cell of the cylinder search's grid: four cylinder radii, but at most 20 point spacings (some 400
    points of a surface a cell) and at least one radius. A cell costs a hash lookup (a cache miss) and its
    points a test each; on a 1 M-point terrain (r = 5 spacings) cells of 1, 2, 3 and 4 radii took 2.7, 1.06,
    0.76 and 0.71 s an epoch."""
    return float(max(radius, min(4.0 * radius, 20.0 * spacing))) if spacing > 0 else radius


def epoch_grids(R: NDArray, C: NDArray, projection_scale: float, spacings=None, sample: int = 1000):
    """(reference's grid, compared's grid, (their spacings)): both with octants, cells of :func:`cylinder_cell`
    (the reference's also serves its normals' balls where its cells are one to four ball radii:
    :func:`core_normals`). Spacings not given (every scale given, so none is suggested from them) are measured
    on the grids themselves, each first built at four cylinder radii (the cell of all but clouds dense enough
    to hold ~80 points a cylinder; rebuilt finer there): a median of ``sample`` exact nearest-neighbour
    distances, without sorting the cloud (bunny: 0.5 against 1.8 ms). Epochs under
    :data:`..kernels.cache.SERIAL_BELOW` points each are gridded side by side, one on each core."""
    r = 0.5 * projection_scale
    if spacings is not None:
        cell = cylinder_cell(r, max(spacings))
        gR, gC = _both(lambda: _grid(R, cell, "projection_scale"), lambda: _grid(C, cell, "projection_scale"), R, C)
        return gR, gC, tuple(spacings)
    first = cylinder_cell(r, np.inf)
    (gR, sR), (gC, sC) = _both(lambda: _measured(R, first, sample), lambda: _measured(C, first, sample), R, C)
    cell = cylinder_cell(r, max(sR, sC))
    if cell != first:  # (dense epochs: cells of 20 spacings)
        gR, gC = _both(lambda: _grid(R, cell, "projection_scale"), lambda: _grid(C, cell, "projection_scale"), R, C)
    return gR, gC, (sR, sC)


def _measured(P: NDArray, cell: float, sample: int):
    """(P's grid of ``cell``, P's spacing measured on it)."""
    from scanqc.registration.cloud.preprocess import measure_spacing

    g = _grid(P, cell, "projection_scale")
    return g, measure_spacing(P, sample=sample, grid=g)


def _both(first, second, R: NDArray, C: NDArray):
    """(first(), second()): side by side where both epochs are small enough to grid on one thread each."""
    from scanqc.registration.kernels.cache import SERIAL_BELOW, side_by_side

    if max(len(R), len(C)) < SERIAL_BELOW:
        return side_by_side(first, second)
    return first(), second()


def spatial_order(grid, points: NDArray) -> tuple[NDArray[np.int64], Any]:
    """(order, a grid of the points or None): an order of the points by the grid's cells, so the core points
    visited touch the grids' memory in runs (normals at 1 M core points: 1.26 against 1.64 s in their random
    order), and their own grid on the grid's table where every point is in one of its cells
    (:func:`..kernels.cells.sorted_into`)."""
    from scanqc.registration.kernels.cells import sorted_into

    return sorted_into(grid, points)


def unsorted(out: dict, order: NDArray) -> dict:
    """Arrays computed on ``points[order]`` back in the points' own order, ``out`` emptied as they are (each
    sorted array freed once copied, where the caller holds no other reference: 10 M core points peaked at 3.5 GB
    with every array copied before any was freed)."""
    res = {}
    for k in list(out):
        v = out.pop(k)
        back = np.empty_like(v)
        back[order] = v
        res[k] = back
        del v
    return res


def distances(
    reference: NDArray,
    compared: NDArray,
    core: NDArray,
    normals: NDArray,
    *,
    projection_scale: float,
    max_depth: float,
    median: bool,
    registration_error: float,
    spacing: float = 0.0,
    grids=None,
) -> dict:
    """The per-core-point arrays: distance, lod, significant, n1, n2, s1, s2 (NaN / False where none).
    ``grids``: the epochs' :func:`epoch_grids`, if built already (else built at ``spacing``)."""
    from scanqc.registration.kernels.cylinder import cylinders

    r = 0.5 * projection_scale
    gR, gC, _ = grids if grids is not None else epoch_grids(reference, compared, projection_scale, (spacing,))
    a, n1 = cylinders(gR, core, normals, r, max_depth, median)
    b, n2 = cylinders(gC, core, normals, r, max_depth, median)
    dist = b[:, 0] - a[:, 0]
    s1, s2 = a[:, 1], b[:, 1]
    out = {"distance": dist, "n1": n1, "n2": n2, "s1": s1, "s2": s2}
    return out | level_of_detection(out, registration_error)


def level_of_detection(out: dict, registration_error: float) -> dict:
    """``lod`` and ``significant`` of the arrays :func:`distances` returns, for a registration error."""
    s1, s2, n1, n2 = out["s1"], out["s2"], out["n1"], out["n2"]
    with np.errstate(invalid="ignore", divide="ignore"):
        lod = Z95 * (np.sqrt(s1 * s1 / n1 + s2 * s2 / n2) + registration_error)
    lod[(n1 < 2) | (n2 < 2)] = np.nan
    with np.errstate(invalid="ignore"):
        sig = np.abs(out["distance"]) > lod
    return {"lod": lod, "significant": sig & np.isfinite(lod)}


def estimate_registration_error(out: dict) -> float:
    """The spread of the distances that the cylinders' own noise does not explain: the distances' robust
    spread (1.4826 MAD about their median: a change over a minority of the surface barely moves it) less, in
    quadrature, the median of sqrt(s1^2 / n1 + s2^2 / n2). What a registration error (and a calibration
    difference between the epochs) adds to every distance; 0 when the noise explains it all."""
    ok = (out["n1"] >= 2) & (out["n2"] >= 2) & np.isfinite(out["distance"])
    if ok.sum() < 10:
        return 0.0
    d = out["distance"][ok]
    spread = 1.4826 * float(np.median(np.abs(d - np.median(d))))
    noise = np.sqrt(out["s1"][ok] ** 2 / out["n1"][ok] + out["s2"][ok] ** 2 / out["n2"][ok])
    return float(np.sqrt(max(0.0, spread**2 - float(np.median(noise)) ** 2)))
