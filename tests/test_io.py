"""Every reader on real and generated files, and every bad-input path (typed error naming the file)."""

import numpy as np
import pytest

from scanqc.registration import InputError, Mesh, PointCloud, load, load_mesh, load_points, save_points
from scanqc.registration.io import available_formats

from .conftest import BUNNY, SAMPLES


def test_real_stanford_scan_reads_vertices_only():
    pc = load(BUNNY / "bun000.ply")  # has a range_grid element and no faces
    assert isinstance(pc, PointCloud)
    assert len(pc) == 40256
    assert pc.meta["dropped_nonfinite"] == 0


def test_real_meshes_read_as_meshes():
    m = load(SAMPLES / "cad" / "featuretype.STL")
    assert isinstance(m, Mesh) and len(m.vertices) == 1722 and len(m.faces) == 3476
    z = load(BUNNY / "reconstruction" / "bun_zipper_res2.ply")  # PLY with faces -> mesh
    assert isinstance(z, Mesh) and len(z.faces) == 16301
    pts = load_points(BUNNY / "reconstruction" / "bun_zipper_res2.ply")  # the same file as points: its used vertices
    assert isinstance(pts, PointCloud) and len(pts) <= 8171


@pytest.fixture
def cloud(rng):
    P = rng.normal(size=(500, 3))
    N = rng.normal(size=(500, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    C = rng.uniform(0, 1, size=(500, 3))
    return PointCloud(P, C, N, "synthetic")


@pytest.mark.parametrize("ext", [".ply", ".pcd"])
def test_binary_roundtrip_keeps_colors_and_normals(tmp_path, cloud, ext):
    f = tmp_path / f"c{ext}"
    save_points(f, cloud)
    back = load(f)
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-6)
    np.testing.assert_allclose(back.normals, cloud.normals, atol=1e-6)
    np.testing.assert_allclose(back.colors, cloud.colors, atol=1 / 255)


def test_xyz_with_normals(tmp_path, cloud):
    f = tmp_path / "c.xyz"
    save_points(f, cloud)
    back = load(f)
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-8)
    np.testing.assert_allclose(back.normals, cloud.normals, atol=1e-8)


def test_csv_with_header_and_rgb(tmp_path, cloud):
    f = tmp_path / "c.csv"
    rgb = np.round(cloud.colors * 255)
    np.savetxt(f, np.hstack([cloud.points, rgb]), delimiter=",", header="x,y,z,red,green,blue", comments="", fmt="%.9g")
    back = load(f)
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-8)
    np.testing.assert_allclose(back.colors, rgb / 255, atol=1e-9)


def test_pts_with_count_line_intensity_and_rgb(tmp_path, cloud):
    f = tmp_path / "c.pts"
    rgb = np.round(cloud.colors * 255)
    body = np.hstack([cloud.points, np.full((len(cloud), 1), -1200), rgb])
    f.write_text(f"{len(cloud)}\n" + "\n".join(" ".join(f"{v:.9g}" for v in row) for row in body) + "\n")
    back = load(f)
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-8)
    np.testing.assert_allclose(back.colors, rgb / 255, atol=1e-9)


def test_npy(tmp_path, cloud):
    f = tmp_path / "c.npy"
    np.save(f, cloud.points)
    np.testing.assert_allclose(load(f).points, cloud.points)


@pytest.mark.parametrize("ext", [".stl", ".obj", ".off", ".glb", ".ply"])
def test_mesh_formats(tmp_path, ext):
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    f = tmp_path / f"box{ext}"
    box.export(str(f))
    m = load_mesh(f)
    assert len(m.faces) == 12
    assert m.area == pytest.approx(22.0, rel=1e-6)


def test_nan_rows_are_dropped_and_counted(tmp_path):
    f = tmp_path / "n.xyz"
    f.write_text("0 0 0\nnan nan nan\n1 0 0\n0 1 0\ninf 0 0\n")
    pc = load(f)
    assert len(pc) == 3 and pc.meta["dropped_nonfinite"] == 2


def test_mesh_sampling_is_area_uniform_and_seeded():
    m = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
    a = m.sample_points(2.0, seed=1)
    b = m.sample_points(2.0, seed=1)
    np.testing.assert_array_equal(a.points, b.points)
    assert len(a) == pytest.approx(m.area / 4.0, rel=0.01)


# ----------------------------------------------------------------------------- bad input
def _bad(tmp_path, name, content):
    f = tmp_path / name
    if isinstance(content, bytes):
        f.write_bytes(content)
    else:
        f.write_text(content)
    return f


@pytest.mark.parametrize(
    "name,content,why",
    [
        ("empty.ply", b"", "empty"),
        ("nan.xyz", "nan nan nan\nnan nan nan\n", "NaN"),
        ("garbage.xyz", "hello world\nthis is not a cloud\n", "no points|parse"),
        ("two_cols.csv", "1,2\n3,4\n", "3 columns"),
        ("notply.ply", "solid x\nfacet\n", "not a PLY"),
        (
            "truncated.ply",
            "ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\n"
            "property float y\nproperty float z\nend_header\n\x00\x01",
            "truncated",
        ),
        (
            "short_ascii.ply",
            "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n1 2 3\n4 5 6\n",
            "truncated",
        ),
        ("noheader.ply", "ply\nformat ascii 1.0\nelement vertex 3\n", "end_header"),
        ("novert.ply", "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nend_header\n", "no vertices"),
        ("bad.stl", "solid nothing\nendsolid nothing\n", "triangles|mesh"),
        ("bad.obj", "# only a comment\n", "triangles|mesh"),
        ("bad.pcd", "not a pcd at all\n", "not a PCD"),
        (
            "short.pcd",
            "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 9\nHEIGHT 1\n"
            "POINTS 9\nDATA ascii\n1 2 3\n",
            "truncated|no points",
        ),
        ("bad.npy", b"\x93NUMPY garbage", "npy"),
        ("mystery.foo", "1 2 3\n", "unknown format"),
    ],
)
def test_bad_files_raise_typed_error_naming_the_file(tmp_path, name, content, why):
    f = _bad(tmp_path, name, content)
    with pytest.raises(InputError, match=why) as ei:
        load(f)
    assert ei.value.path == str(f)
    assert name in str(ei.value)


def test_missing_and_directory(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load(tmp_path / "nope.ply")
    with pytest.raises(InputError, match="not a regular file"):
        load(tmp_path)


def test_load_mesh_refuses_point_file():
    with pytest.raises(InputError, match="not a triangle mesh"):
        load_mesh(BUNNY / "bun000.ply")


def test_wrong_shapes_rejected():
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        PointCloud(np.zeros((5, 2)))
    with pytest.raises(InputError, match="rows"):
        PointCloud(np.zeros((5, 3)), colors=np.zeros((4, 3)))
    with pytest.raises(InputError, match="index vertices"):
        Mesh(np.zeros((3, 3)), np.array([[0, 1, 5]]))


def test_unwritable_format(tmp_path, cloud):
    with pytest.raises(InputError, match="cannot write"):
        save_points(tmp_path / "c.stl", cloud)


def test_formats_table_lists_what_load_reads():
    f = available_formats()
    assert ".pcd" in f["points"] and ".stl" in f["mesh"] and ".ply" in f["mesh"]


def test_pcd_with_words_in_its_data_is_refused(tmp_path):
    p = tmp_path / "bad.pcd"
    p.write_text(
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
        "np.float64(1.0) 2 3\n4 5 6\n"
    )
    with pytest.raises(InputError, match="not numbers"):
        load_points(p)


def test_the_long_line_check_agrees_with_counting_every_line(tmp_path, rng):
    """scanqc.registration.io.common.longest_line_ok (newlines found with numpy, a block at a time) refuses a
    file exactly when one of its lines is longer than the limit, wherever the lines cross blocks."""
    from scanqc.registration.errors import InputError
    from scanqc.registration.io.common import longest_line_ok

    limit = 64
    for trial in range(60):
        lengths = rng.integers(0, limit + 3 if trial % 2 else limit + 1, rng.integers(1, 40))
        body = b"\n".join(b"x" * int(k) for k in lengths) + (b"\n" if trial % 3 else b"")
        p = tmp_path / f"{trial}.xyz"
        p.write_bytes(body)
        too_long = max(len(s) for s in body.split(b"\n")) > limit
        if too_long:
            with pytest.raises(InputError, match="line longer"):
                longest_line_ok(p, limit=limit)
        else:
            longest_line_ok(p, limit=limit)
