"""scanqc.registration.io.stl: binary STL read without trimesh gives trimesh's mesh, vertex for vertex."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from scanqc.registration import InputError, load_mesh
from scanqc.registration.io.stl import RECORD, is_binary, read_binary_stl

SAMPLES = Path(__file__).resolve().parents[1] / "samples" / "cad"


def trimesh_mesh(p):
    m = trimesh.load(str(p), force="mesh", process=True, validate=False)
    return np.asarray(m.vertices), np.asarray(m.faces)


def write_stl(p, corners):
    blob = np.zeros(len(corners), RECORD)
    blob["corners"] = corners
    with open(p, "wb") as f:
        f.write(b"\0" * 80 + np.uint32(len(corners)).tobytes() + blob.tobytes())


@pytest.mark.parametrize("name", ["featuretype.STL", "plate_holes.STL"])
def test_a_real_part_reads_as_trimesh_reads_it(name):
    v, f = trimesh_mesh(SAMPLES / name)
    m = load_mesh(SAMPLES / name)
    assert np.array_equal(m.vertices, v) and np.array_equal(m.faces, f)


def test_welding_follows_trimesh_on_near_and_far_duplicates(tmp_path):
    rng = np.random.default_rng(3)
    base = rng.normal(size=(400, 3)).astype(np.float32) * 50
    tri = base[rng.integers(0, 400, (3000, 3))]  # corners shared by many triangles, in a random order
    tri[::7, 0] += np.float32(1e-3)  # some copies moved: new vertices
    write_stl(tmp_path / "t.stl", tri)
    v, f = trimesh_mesh(tmp_path / "t.stl")
    m = read_binary_stl(tmp_path / "t.stl")
    assert is_binary(tmp_path / "t.stl")
    assert np.array_equal(m.vertices, v) and np.array_equal(m.faces, f)
    assert len(m.vertices) < 3 * len(tri)


def test_a_nan_corner_or_no_triangle_is_refused_and_a_lying_count_is_not_binary(tmp_path):
    tri = np.zeros((2, 3, 3), np.float32)
    tri[1, 2, 1] = np.nan
    write_stl(tmp_path / "nan.stl", tri)
    with pytest.raises(InputError, match="1 of 2 triangles have NaN"):
        load_mesh(tmp_path / "nan.stl")
    write_stl(tmp_path / "none.stl", np.zeros((0, 3, 3), np.float32))
    with pytest.raises(InputError):
        load_mesh(tmp_path / "none.stl")
    write_stl(tmp_path / "cut.stl", np.ones((5, 3, 3), np.float32))
    (tmp_path / "cut.stl").write_bytes((tmp_path / "cut.stl").read_bytes()[:-30])  # the count says 5, 4.4 are there
    assert not is_binary(tmp_path / "cut.stl")
    with pytest.raises(InputError, match="cut.stl"):
        load_mesh(tmp_path / "cut.stl")
