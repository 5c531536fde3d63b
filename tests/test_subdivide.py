"""scanqc.registration.mesh.subdivide: long CAD triangles split in their own plane (the deviations' float32 BVH
needs short ones), checked against the properties a split must keep and against trimesh's split."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from trimesh.remesh import subdivide_to_size

from scanqc.registration import load_mesh
from scanqc.registration.mesh.subdivide import split_long_edges, unique_edges

CAD = Path(__file__).resolve().parents[1] / "samples" / "cad" / "featuretype.STL"


def triangles(V, F, of):
    """The triangles as corner tuples from their smallest corner (winding kept), with their source face."""
    out = []
    for tri, o in zip(np.round(V[F], 9), of):
        rows = [tuple(r) for r in tri]
        j = min(range(3), key=lambda i: rows[i])
        out.append((tuple(rows[j:] + rows[:j]), int(o)))
    return sorted(out)


@pytest.mark.parametrize("fraction", [1 / 5, 1 / 20, 1 / 60])
def test_a_closed_part_split_keeps_its_surface_and_matches_trimesh(fraction):
    m = load_mesh(CAD)
    bound = float(np.linalg.norm(np.ptp(m.vertices, axis=0))) * fraction
    V, F, of = split_long_edges(m.vertices, m.faces, bound)
    edges, _ = unique_edges(F, len(V))
    assert np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1).max() <= bound
    assert np.array_equal(V[: len(m.vertices)], m.vertices)  # the input's vertices keep their indices
    split, whole = trimesh.Trimesh(V, F, process=False), trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert split.is_watertight and split.is_winding_consistent and whole.is_watertight
    assert split.area == pytest.approx(whole.area, rel=1e-12)
    assert np.allclose(np.bincount(of, split.area_faces, len(m.faces)), whole.area_faces, rtol=1e-9, atol=1e-12)
    n = whole.face_normals[of]  # each piece lies in its source face, wound the same way
    assert np.all(np.einsum("ij,ij->i", split.face_normals, n) > 1 - 1e-9)
    assert np.allclose(np.einsum("ij,ij->i", V[F[:, 0]] - m.vertices[m.faces[of, 0]], n), 0, atol=1e-9)
    V2, F2, of2 = subdivide_to_size(m.vertices, m.faces, max_edge=bound, max_iter=20, return_index=True)
    assert triangles(V, F, of) == triangles(np.asarray(V2), np.asarray(F2), np.asarray(of2))


def test_a_short_mesh_is_left_alone_and_a_bad_bound_refused():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    V2, F2, of = split_long_edges(V, F, 2.0)
    assert np.array_equal(V2, V) and np.array_equal(F2, F) and of.tolist() == [0]
    with pytest.raises(ValueError):
        split_long_edges(V, F, 0.0)
