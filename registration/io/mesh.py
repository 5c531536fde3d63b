"""Meshes through trimesh (ASCII STL, OBJ, OFF, PLY with faces, GLB), binary STL by :mod:`.stl`; STEP
through OpenCascade (:mod:`scanqc.registration.cad.step`: B-rep faces and PMI), or cascadio when OCP is not installed or
``SCANQC_STEP_READER=cascadio`` asks for it (a tessellation only: no features, no GD&T)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from scanqc.registration.errors import InputError
from scanqc.registration.geometry import Mesh
from scanqc.registration.io.common import MAX_COORDINATE
from scanqc.registration.kernels.quiet import native_quiet


def read_mesh(p: Path) -> Mesh:
    if p.suffix.lower() == ".stl":
        from scanqc.registration.io.stl import is_binary, read_binary_stl

        if is_binary(p):
            return _checked(read_binary_stl(p), p)
    import trimesh

    step = p.suffix.lower() in (".step", ".stp")
    if step:
        _check_step(p)
    if step and os.environ.get("SCANQC_STEP_READER", "ocp") == "ocp":
        from scanqc.registration.cad.step import available, read_step

        if available():
            return _checked(read_step(p), p)
    if step:
        try:
            import cascadio  # noqa: F401  (trimesh's STEP loader)
        except ImportError:
            raise InputError("reading STEP needs the package 'cascadio' (pip install cascadio)", path=str(p)) from None
    try:
        with native_quiet(step):
            m = trimesh.load(str(p), force="mesh", process=True, validate=False)
    except Exception:  # trimesh raises many types on bad input; their text may quote the file or a temp path
        what = "not a valid STEP file" if step else f"not a valid {p.suffix.lower().lstrip('.').upper()} mesh"
        raise InputError(f"cannot read mesh ({what})", path=str(p)) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise InputError("no triangles could be read", path=str(p))
    v = np.asarray(m.vertices, dtype=np.float64)
    _check_vertices(v, p)
    colors = None
    try:
        vc = getattr(m.visual, "vertex_colors", None)
        if vc is not None and len(vc) == len(v) and m.visual.kind == "vertex":
            colors = np.asarray(vc[:, :3], dtype=np.float64) / 255.0
    except Exception:  # visuals are optional
        colors = None
    if step:  # cascadio tessellates in metres; weld the per-face patches so edges are shared
        m.merge_vertices(digits_vertex=9)
        v = np.asarray(m.vertices, dtype=np.float64)
    return Mesh(v, np.asarray(m.faces, dtype=np.int64), str(p), colors, "m" if step else None)


def _check_step(p: Path) -> None:
    """Refuse what the native STEP readers cannot take without crashing the process (a pre-check of the text)."""
    from scanqc.registration.cad.part21 import MAX_NESTING, max_nesting

    depth = max_nesting(p.read_text(errors="replace"))
    if depth > MAX_NESTING:
        raise InputError(
            f"cannot read mesh (not a valid STEP file: parentheses nested {depth:,} deep, more than {MAX_NESTING:,})",
            path=str(p),
        )


def _check_vertices(v, p: Path) -> None:
    if not np.all(np.isfinite(v)):
        raise InputError("mesh has NaN or infinite vertices", path=str(p))
    if np.max(np.abs(v)) > MAX_COORDINATE:
        raise InputError(
            f"vertex coordinates up to {np.max(np.abs(v)):.3g} are not plausible (a corrupt file?)", path=str(p)
        )


def _checked(mesh: Mesh, p: Path) -> Mesh:
    _check_vertices(mesh.vertices, p)
    return mesh
