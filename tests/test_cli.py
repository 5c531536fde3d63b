"""The CLI contract (DESIGN.md): JSON on stdout only, exit codes 0 / 1 / 2, one-line reasons."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from scanqc.app.cli import app
from scanqc.registration import load_points
from scanqc.registration.transforms import apply, pose_error

from .conftest import BUNNY, assert_pose_close

REQUIRED = {"status", "T_target_source", "fitness", "inlier_rmse", "voxel_size", "timings"}
TIMINGS = {"preprocess_s", "global_s", "icp_s", "total_s"}


def scanqc(*args, timeout=300):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "scanqc.app.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=BUNNY.parents[1],
    )


def test_align_json_success_real_process(bunny_gt, tmp_path):
    out_file = tmp_path / "aligned.ply"
    p = scanqc("align", BUNNY / "bun045.ply", BUNNY / "bun000.ply", "--json", "--save-aligned", out_file)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)  # exactly one JSON object, nothing else on stdout
    assert p.stdout.count("\n") == 1
    assert REQUIRED <= set(d) and TIMINGS <= set(d["timings"])
    assert d["status"] == "ok"
    T = np.asarray(d["T_target_source"])
    assert T.shape == (4, 4)
    assert_pose_close(T, bunny_gt("bun045", "bun000"), rot_tol_deg=2.0, trans_tol=0.002)
    moved = load_points(out_file).points
    np.testing.assert_allclose(moved, apply(T, load_points(BUNNY / "bun045.ply").points), atol=1e-5)
    assert d["aligned"] == str(out_file)


def test_align_failed_exits_1_with_reason():
    p = scanqc("align", BUNNY / "bun180.ply", BUNNY / "bun000.ply", "--json", "-q")
    assert p.returncode == 1
    d = json.loads(p.stdout)
    assert d["status"] == "failed" and d["reason"]


def test_uniform_noise_fails_exit_1(tmp_path, rng):
    T = load_points(BUNNY / "bun000.ply").points
    f = tmp_path / "noise.xyz"
    np.savetxt(f, rng.uniform(T.min(0), T.max(0), size=(20000, 3)))
    p = scanqc("align", f, BUNNY / "bun000.ply", "--json", "-q")
    assert p.returncode == 1 and json.loads(p.stdout)["status"] == "failed"


@pytest.mark.parametrize(
    "make,args_after",
    [
        (lambda d: d / "missing.ply", []),
        (lambda d: (d / "empty.ply").write_bytes(b"") and d / "empty.ply" or d / "empty.ply", []),
        (lambda d: (d / "x.foo").write_text("1 2 3\n") and d / "x.foo", []),
        (lambda d: (d / "nan.xyz").write_text("nan nan nan\n" * 50) and d / "nan.xyz", []),
        (lambda d: (d / "few.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n") and d / "few.xyz", []),
        (lambda d: BUNNY / "bun045.ply", ["--voxel", "-1"]),
        (lambda d: BUNNY / "bun045.ply", ["--method", "go-icp"]),
        (lambda d: BUNNY / "bun045.ply", ["--global", "teaser"]),
        (lambda d: BUNNY / "bun045.ply", ["--trim", "3"]),
        (lambda d: BUNNY / "bun045.ply", ["--init", str(BUNNY / "bun.conf")]),
    ],
)
def test_bad_input_exits_2_one_line_no_traceback(tmp_path, make, args_after):
    src = make(tmp_path)
    p = scanqc("align", src, BUNNY / "bun000.ply", "--json", "-q", *args_after)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stdout == ""
    assert "Traceback" not in p.stderr
    assert p.stderr.strip(), "a reason must be given"


def test_human_output_and_init(tmp_path, bunny_gt):
    init = tmp_path / "init.txt"
    np.savetxt(init, bunny_gt("bun045", "bun000"))
    r = CliRunner().invoke(
        app, ["align", str(BUNNY / "bun045.ply"), str(BUNNY / "bun000.ply"), "--init", str(init), "-q"]
    )
    assert r.exit_code == 0, r.output
    assert r.output.startswith("OK:") and "T_target_source" in r.output and "ICP levels" in r.output


def test_failed_registration_does_not_write_aligned_file(tmp_path):
    out_file = tmp_path / "never.ply"
    p = scanqc("align", BUNNY / "bun180.ply", BUNNY / "bun000.ply", "-q", "--save-aligned", out_file)
    assert p.returncode == 1 and not out_file.exists()
    assert "registration failed" in p.stderr


def test_help_and_version_are_fast_and_light():
    p = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "scanqc.app.cli", "--help"], capture_output=True, text=True
    )
    assert p.returncode == 0 and "align" in p.stdout
    assert "open3d" not in p.stderr and "trimesh" not in p.stderr and "numba" not in p.stderr  # heavy imports stay lazy
    v = scanqc("--version")
    assert v.returncode == 0 and v.stdout.startswith("scanqc ")


def test_align_never_loads_open3d_scipy_or_numba():
    """The pairwise path (reading PLY, FPFH, RANSAC, ICP, the trust checks) is ours and small_gicp's: Open3D's
    import alone was 0.25-0.40 s of a 1 s command."""
    p = subprocess.run(
        [
            sys.executable,
            "-X",
            "importtime",
            "-m",
            "scanqc.app.cli",
            "align",
            BUNNY / "bun045.ply",
            BUNNY / "bun000.ply",
            "--json",
            "-q",
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0 and json.loads(p.stdout)["status"] == "ok"
    loaded = {
        line.split("|")[-1].strip().split(".")[0] for line in p.stderr.splitlines() if line.startswith("import time:")
    }
    assert not loaded & {"open3d", "scipy", "numba", "trimesh"}, loaded & {"open3d", "scipy", "numba", "trimesh"}


def test_pose_json_matches_library(bunny):
    from scanqc.registration import align

    p = scanqc("align", BUNNY / "bun045.ply", BUNNY / "bun000.ply", "--json", "-q", "--seed", "3")
    lib = align(bunny("bun045"), bunny("bun000"), seed=3)
    rot, trans = pose_error(np.asarray(json.loads(p.stdout)["T_target_source"]), lib.T_target_source)
    assert rot < 1e-4 and trans < 1e-6  # same seed, same pose (the CLI reads the same points)
