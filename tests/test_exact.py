"""Deviations to a STEP part's exact surfaces, not to its tessellation's chords."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import Mesh
from scanqc.registration.inspection.deviation import Surface

from .partscan import sample

ROOT = Path(__file__).resolve().parents[1]
CTC1 = ROOT / "samples" / "cad" / "nist_pmi" / "nist_ctc_01_asme1_ap242.stp"


@pytest.fixture(scope="module")
def ctc1():
    from scanqc.registration import load_mesh

    return load_mesh(CTC1)


def _interior(mesh, P, margin):
    """Points farther than ``margin`` from every mesh edge between two faces (a face's trim)."""
    from scipy.spatial import cKDTree

    from scanqc.registration.gdt.features import edge_points

    E = edge_points(mesh, mesh.brep.triangle_face, margin / 4)
    d, _ = cKDTree(E).query(P, k=1)
    return d > margin


def test_a_scan_on_the_exact_surfaces_reads_zero_and_a_known_change_exactly(ctc1):
    """Points put exactly on CTC-01's cylinders and planes (tests/partscan.py, no noise), datum B's
    d35 bore enlarged 0.02: the bore reads -0.0100 and every other point 0, to 1e-6, where the
    tessellation alone (chord error up to 0.019 mm on this 800 mm part) reads them wrong by micrometres."""
    P, fid = sample(ctc1, 40_000, noise=0.0, errors={"enlarge": [((91, 90), 0.02)]}, seed=3)
    kind = np.array([ctc1.brep.face(int(i)).kind for i in fid])
    keep = np.isin(kind, ("plane", "cylinder")) & _interior(ctc1, P, 0.5)
    bore = keep & np.isin(fid, (90, 91))
    rest = keep & ~bore
    exact = Surface(ctc1).signed_distance(P).signed
    assert np.max(np.abs(exact[bore] + 0.01)) < 1e-6 and bore.sum() > 200
    assert np.percentile(np.abs(exact[rest]), 99.9) < 1e-6
    chords = Surface(
        Mesh(ctc1.vertices, ctc1.faces, "chords", None, ctc1.units, brep=replace(ctc1.brep, deflection=0.0))
    )
    off = chords.signed_distance(P).signed
    assert np.percentile(np.abs(off[rest & (kind == "cylinder")]), 99) > 1e-3  # what the correction takes out


def test_exact_surfaces_that_disagree_with_their_triangles_are_not_used(ctc1):
    """A face whose surface was read wrongly (here: every plane's sense flipped) keeps the mesh's
    distances: the exact surfaces are checked against the triangles before use. Points 0.01 out of
    CTC-01's planes read +0.01 with the right B-rep and the wrong one (a flipped exact surface would
    read -0.01, within the chord error's reach of the mesh's value)."""
    flipped = tuple(replace(f, outward=not f.outward) if f.kind == "plane" else f for f in ctc1.brep.faces)
    wrong = Mesh(ctc1.vertices, ctc1.faces, "wrong", None, ctc1.units, brep=replace(ctc1.brep, faces=flipped))
    P, fid = sample(ctc1, 20_000, noise=0.0, seed=5)
    plane = np.array([ctc1.brep.face(int(i)).kind == "plane" for i in fid]) & _interior(ctc1, P, 0.5)
    out = np.array(
        [
            np.asarray(f.params["normal"]) * (1 if f.outward else -1) if f.kind == "plane" else np.zeros(3)
            for f in (ctc1.brep.face(int(i)) for i in fid)
        ]
    )
    Q = P[plane] + 0.01 * out[plane]
    for mesh in (ctc1, wrong):
        assert np.allclose(Surface(mesh).signed_distance(Q).signed, 0.01, atol=1e-6), mesh.name
