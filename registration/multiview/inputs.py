"""The first stage of a stitch: the inputs named, validated, deduplicated and prepared with one
voxel for all, and the scales every later stage derives from."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.preprocess import auto_voxel
from scanqc.registration.config import AlignConfig, IcpLevel, StitchConfig
from scanqc.registration.errors import InputError
from scanqc.registration.geometry import PointCloud
from scanqc.registration.io import load_scans
from scanqc.registration.multiview.results import ScanReport
from scanqc.registration.pairwise.pipeline import PreparedCloud, check_given_voxels, finest_voxel, prepare


def unique_names(names: list[str]) -> list[str]:
    out, seen = [], {}
    for nm in names:
        k = seen.get(nm, 0)
        seen[nm] = k + 1
        out.append(nm if k == 0 else f"{nm}#{k + 1}")
    return out


def file_names(paths) -> list[str]:
    """Scans by file name; the path as given where different files share a name; "#2" for a repeat."""
    base = [_text(Path(p).name) for p in paths]
    real = [os.path.realpath(p) for p in paths]
    names = [b if len({r for bb, r in zip(base, real) if bb == b}) == 1 else _text(p) for b, p in zip(base, paths)]
    return unique_names(names)


def _text(path) -> str:
    """A name that can always be written as text (bytes that are not UTF-8 become U+FFFD)."""
    return os.fsencode(str(path)).decode("utf-8", "replace")


def read_scans(paths, names, say) -> tuple[list[PointCloud], list[ScanReport]]:
    """Load every file; an unreadable one is reported (and left out), never fatal. A file of several
    scans (E57, PTX) gives each, named "FILE#NAME", with its stored pose in ``meta["stored_pose"]``."""
    clouds, skipped = [], []
    for k, (p, nm) in enumerate(zip(paths, names)):
        say("load", 0.05 * k / len(paths), f"reading {nm}")
        try:
            scans = load_scans(p)
        except InputError as exc:
            skipped.append(ScanReport(name=nm, status="unreadable", reason=exc.reason))
            continue
        if len(scans) == 1:
            clouds.append(replace(scans[0].cloud, name=nm))
            continue
        labels = unique_names([str(s.cloud.meta.get("scan_name") or f"scan {i}") for i, s in enumerate(scans)])
        for s, lab in zip(scans, labels):
            meta = {**s.cloud.meta, "container": nm, "stored_pose": s.pose}
            clouds.append(replace(s.cloud, name=f"{nm}#{lab}", meta=meta))
    return clouds, skipped


def stored_poses(clouds, prepared) -> tuple[dict[int, NDArray], list[str]]:
    """The stored poses (to their file's frame) of the prepared scans that came from one multi-scan
    file, by index; and what to say about them. A file whose scans carry no pose (or only the
    identity) is stitched from scratch, said once; within a file that has poses a scan without one
    stands at the file's origin (E57's rule for an absent pose)."""
    by_name = {c.name: c.meta for c in clouds if isinstance(c, PointCloud) and "container" in c.meta}
    files: dict[str, list] = {}
    for m in by_name.values():
        files.setdefault(m["container"], []).append(m["stored_pose"])
    posed = {f for f, Ts in files.items() if any(T is not None and not np.allclose(T, np.eye(4)) for T in Ts)}
    notes = [f"{f}: its scans carry no stored poses; stitched from scratch" for f in files if f not in posed]
    if len(posed) > 1:  # two files' frames are unrelated: their poses cannot be compared
        notes.append(
            f"stored poses of {len(posed)} files are not compared across files; each file's scans start from their own"
        )
    guesses = {}
    for i, p in enumerate(prepared):
        m = by_name.get(p.name)
        if m is not None and m["container"] in posed:
            guesses[i] = (
                m["container"],
                np.eye(4) if m["stored_pose"] is None else np.asarray(m["stored_pose"], np.float64),
            )
    return guesses, notes


@dataclass(frozen=True, eq=False)
class ScanSet:
    """The usable scans, prepared; the inputs left out (duplicates, unreadable) by name; the sensor
    origins known per scan (scan frame); and the input order for the reports."""

    prepared: tuple[PreparedCloud, ...]
    skipped: dict[str, ScanReport]
    sensors: dict[str, NDArray]
    order: tuple[str, ...]


def prepare_scans(clouds, names, config: StitchConfig, *, skipped=(), order=None, viewpoints=None) -> ScanSet:
    reports = {s.name: s for s in skipped}
    prepared, seen, sensors = [], {}, {}
    for c, nm in zip(clouds, names):
        P = c.points if isinstance(c, PointCloud) else np.asarray(c, dtype=np.float64)
        if isinstance(c, PointCloud) and c.meta.get("viewpoint") is not None:
            sensors[nm] = np.asarray(c.meta["viewpoint"], dtype=np.float64)
        try:
            key = hashlib.sha1(np.ascontiguousarray(P, dtype=np.float64).tobytes()).hexdigest()
            if key in seen:
                reports[nm] = ScanReport(
                    name=nm, status="duplicate", reason=f"same points as {seen[key]}: left out", n_points=len(P)
                )
                continue
            p = prepare(
                PointCloud(P, c.colors, None, nm) if isinstance(c, PointCloud) else P, config=config.align, name=nm
            )
            if config.align.method == "colored" and p.colors is None:
                raise InputError("no colours, and colored ICP needs them (stitch it with point_to_plane)")
        except InputError as exc:
            reports[nm] = ScanReport(name=nm, status="unreadable", reason=exc.reason, n_points=int(np.size(P) // 3))
            continue
        seen[key] = nm
        prepared.append(p)
    sensors.update({k: np.asarray(v, dtype=np.float64) for k, v in (viewpoints or {}).items()})
    return ScanSet(
        prepared=tuple(prepared), skipped=reports, sensors=sensors, order=tuple(order if order is not None else names)
    )


@dataclass(frozen=True)
class Scales:
    """One global voxel for all scans, the finest level, and the pairwise registration settings:
    edges only need the coarse pose (global stage + ICP at the global voxel, judged there); the
    fine alignment is the joint multi-view ICP's job."""

    voxel: float
    finest: float
    pair_config: AlignConfig


def scales(prepared, config: StitchConfig) -> Scales:
    """The coarsest automatic voxel among the scans of the common scale: a scan whose own voxel is over
    3x the median (another object, other units) does not set it; it is left out later if it cannot
    be used at the common voxel."""
    a = config.align
    check_given_voxels(a, [p.spacing for p in prepared])
    V = a.voxel_size
    if V is None:
        vs = [auto_voxel(p.points, target_points=a.target_points, spacing=p.spacing) for p in prepared]
        V = max(v for v in vs if v <= 3.0 * float(np.median(vs)))
    pair = replace(
        a,
        voxel_size=float(V),
        levels=a.levels or (IcpLevel(voxel=float(V), max_iterations=20),),
        hypotheses=min(a.hypotheses, config.pair_hypotheses),
        agreeing_hypotheses=min(a.agreeing_hypotheses, config.pair_hypotheses),
    )
    return Scales(voxel=float(V), finest=finest_voxel(V, [p.spacing for p in prepared]), pair_config=pair)
