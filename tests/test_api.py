"""REST API through FastAPI's TestClient: a real inspection job end to end, every bad-input case,
the queue bound, restart survival, the token rule."""

from __future__ import annotations

import io
import time
import zipfile

import pytest

from .conftest import BUNNY, SAMPLES

fastapi = pytest.importorskip("fastapi")
from fastapi.testclient import TestClient  # noqa: E402


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from scanqc.app.api.app import create_app

    app = create_app(data_dir=str(tmp_path_factory.mktemp("api")), max_upload_mb=5, workers=1)
    with TestClient(app) as c:
        yield c


def _files(scan, cad):
    return {"scan": (scan.name, scan.read_bytes()), "cad": (cad.name, cad.read_bytes())}


def _wait(client, url, timeout=180):
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = client.get(url).json()
        if job["status"] in ("done", "failed"):
            return job
        time.sleep(0.5)
    raise AssertionError(f"job did not finish: {job}")


def test_health(client):
    r = client.get("/api/health")
    assert r.status_code == 200 and r.json()["status"] == "ok" and r.json()["version"]


def test_inspection_upload_poll_download(client):
    r = client.post(
        "/api/inspections",
        files=_files(SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"),
        data={"tolerance": "0.004"},
    )
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    job = _wait(client, f"/api/inspections/{job_id}")
    assert job["status"] == "done", job
    assert job["verdict"] == "fail" and job["result"]["stats"]["n"] == 52787 and 0 <= job["progress"] <= 1
    pdf = client.get(f"/api/inspections/{job_id}/report.pdf")
    assert pdf.status_code == 200 and pdf.content[:4] == b"%PDF"
    csv = client.get(f"/api/inspections/{job_id}/deviations.csv")
    assert csv.text.splitlines()[0] == "x,y,z,deviation"
    listing = client.get("/api/inspections").json()
    assert listing["items"][0]["id"] == job_id and listing["items"][0]["verdict"] == "fail"
    assert client.delete(f"/api/inspections/{job_id}").status_code == 200
    assert client.get(f"/api/inspections/{job_id}").status_code == 404


@pytest.mark.parametrize(
    "files,data,code",
    [
        ({"scan": ("s.ply", b"x")}, {"tolerance": "0.1"}, 422),  # missing cad
        ({"scan": ("s.ply", b"ply"), "cad": ("c.stl", b"solid")}, {}, 422),  # missing tolerance
        ({"scan": ("s.ply", b"ply"), "cad": ("c.stl", b"solid")}, {"tolerance": "-1"}, 422),
        ({"scan": ("s.ply", b"ply"), "cad": ("c.stl", b"solid")}, {"tolerance": "nan"}, 422),
        ({"scan": ("s.ply", b"ply"), "cad": ("c.stl", b"solid")}, {"tolerance": "0.1", "pass_pct": "150"}, 422),
        ({"scan": ("s.docx", b"ply"), "cad": ("c.stl", b"solid")}, {"tolerance": "0.1"}, 415),
        ({"scan": ("s.ply", b"ply"), "cad": ("c.xyz", b"1 2 3")}, {"tolerance": "0.1"}, 415),
        ({"scan": ("s.ply", b""), "cad": ("c.stl", b"solid")}, {"tolerance": "0.1"}, 422),
    ],
)
def test_bad_requests_are_4xx(client, files, data, code):
    r = client.post("/api/inspections", files=files, data=data)
    assert r.status_code == code, r.text
    assert "detail" in r.json()


def test_malformed_file_ends_failed_with_the_reason(client):
    r = client.post(
        "/api/inspections",
        files={
            "scan": ("../../etc/passwd.ply", b"ply\nformat ascii 1.0\nelement vertex 10\nend_header\n1 2"),
            "cad": ("cad.stl", (SAMPLES / "cad" / "featuretype.STL").read_bytes()),
        },
        data={"tolerance": "0.01"},
    )
    assert r.status_code == 202
    job = _wait(client, f"/api/inspections/{r.json()['id']}")
    assert job["status"] == "failed" and job["error"]
    store = client.app.state.store
    assert sorted(p.name for p in store.job_dir(r.json()["id"]).iterdir()) == ["cad.stl", "scan.ply"]


def test_upload_limit_and_unknown_ids(client):
    big = b"0" * (6 * 1024 * 1024)
    r = client.post(
        "/api/inspections", files={"scan": ("s.ply", big), "cad": ("c.stl", b"solid")}, data={"tolerance": "0.1"}
    )
    assert r.status_code == 413
    assert client.get("/api/inspections/nope").status_code == 404
    assert client.get("/api/alignments/nope").status_code == 404
    assert client.delete("/api/inspections/nope").status_code == 404
    assert client.get("/api/inspections?limit=0").status_code == 422


def test_alignment_job(client):
    r = client.post(
        "/api/alignments",
        files={
            "source": ("a.ply", (BUNNY / "bun045.ply").read_bytes()),
            "target": ("b.ply", (BUNNY / "bun000.ply").read_bytes()),
        },
    )
    assert r.status_code == 202
    job = _wait(client, f"/api/alignments/{r.json()['id']}")
    assert job["status"] == "done" and job["result"]["status"] == "ok"
    assert client.get("/api/alignments").json()["items"][0]["id"] == job["id"]
    assert client.delete(f"/api/alignments/{job['id']}").status_code == 200
    assert client.get(f"/api/alignments/{job['id']}").status_code == 404
    assert (
        client.post(
            "/api/alignments", files={"source": ("a.ply", b"1"), "target": ("b.ply", b"1")}, data={"method": "magic"}
        ).status_code
        == 422
    )


def test_comparison_job(client, tmp_path):
    """POST /api/comparisons: the job model of the other kinds, the CLI's summary as its result, the files."""
    from scanqc.registration import PointCloud, load_points, save_points
    from scanqc.registration.transforms import apply, read_stanford_conf

    conf = read_stanford_conf(str(BUNNY / "bun.conf"))
    for n in ("bun000", "bun045"):
        save_points(tmp_path / f"{n}.ply", PointCloud(apply(conf[f"{n}.ply"], load_points(BUNNY / f"{n}.ply").points)))
    files = {
        "reference": ("bun000.ply", (tmp_path / "bun000.ply").read_bytes()),
        "compared": ("bun045.ply", (tmp_path / "bun045.ply").read_bytes()),
    }
    r = client.post("/api/comparisons", files=files, data={"method": "m3c2", "normal_scale": ["0.004", "0.008"]})
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/comparisons/{r.json()['id']}")
    assert job["status"] == "done" and job["kind"] == "comparison" and job["progress"] == 1.0, job
    res = job["result"]
    assert res["status"] == "ok" and res["parameters"]["normal_scales"] == [0.004, 0.008]
    assert res["significant_pct"] < 5
    csv = client.get(f"/api/comparisons/{job['id']}/compare.csv")
    assert csv.status_code == 200 and csv.text.startswith("x,y,z,distance,lod,significant,n1,n2,s1,s2\n")
    assert client.get(f"/api/comparisons/{job['id']}/report.pdf").content.startswith(b"%PDF")
    for data, word in (({"projection_scale": "-2"}, "projection_scale"), ({"method": "m3c3"}, "method")):
        bad = client.post("/api/comparisons", files=files, data=data)
        assert bad.status_code == 422 and word in bad.text
    assert client.post("/api/comparisons", files=files, data={"core_spacng": "1"}).status_code == 422
    far = {**files, "compared": ("far.xyz", b"\n".join(b"%d 0 0" % (1000 + k) for k in range(50)))}
    job = _wait(client, f"/api/comparisons/{client.post('/api/comparisons', files=far).json()['id']}")
    assert job["status"] == "done" and job["result"]["status"] == "failed" and "do not overlap" in job["error"]
    assert client.get(f"/api/comparisons/{job['id']}/compare.csv").status_code == 409


def test_odometry_job(client, tmp_path):
    """POST /api/odometry: a zip of LiDAR frames to the CLI's outputs, served; a zip without frames refused."""
    pytest.importorskip("open3d")
    from bench.simulate_lidar import simulate

    simulate(tmp_path / "seq", frames=500, beams=16, columns=256, first=20)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for f in sorted((tmp_path / "seq" / "frames").iterdir()):
            z.write(f, f"drive/{f.name}")
    r = client.post("/api/odometry", files={"frames": ("drive.zip", buf.getvalue())}, data={"max_range": "80"})
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/odometry/{r.json()['id']}")
    assert job["status"] == "done" and job["kind"] == "odometry" and job["result"]["frames"] == 20, job
    poses = client.get(f"/api/odometry/{job['id']}/poses.txt")
    assert poses.status_code == 200 and len(poses.text.splitlines()) == 20
    assert client.get(f"/api/odometry/{job['id']}/map.laz").content[:4] == b"LASF"
    empty = io.BytesIO()
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("readme.txt", "no frames")
    job = _wait(
        client,
        f"/api/odometry/{client.post('/api/odometry', files={'frames': ('x.zip', empty.getvalue())}).json()['id']}",
    )
    assert job["status"] == "failed" and "no LiDAR sequence" in job["error"]
    bad = client.post("/api/odometry", files={"frames": ("drive.zip", buf.getvalue())}, data={"max_range": "-1"})
    assert bad.status_code == 422 and "max_range" in bad.text


def test_restart_marks_interrupted_jobs_failed(tmp_path):
    from scanqc.app.api.jobs import JobStore

    a = JobStore(tmp_path, workers=1)
    job_id = a.create("inspection", {})
    a.close()
    b = JobStore(tmp_path, workers=1)  # a new server on the same data
    job = b.get(job_id)
    assert job["status"] == "failed" and "server stopped" in job["error"]
    b.close()


def test_queue_bound_answers_429(tmp_path):
    from scanqc.app.api.jobs import JobStore, QueueFull

    s = JobStore(tmp_path, workers=1, max_pending=2)
    s.create("inspection", {})
    s.create("inspection", {})
    with pytest.raises(QueueFull):
        s.create("inspection", {})
    s.close()


def test_token_required_beyond_loopback(tmp_path):
    from scanqc.app.api.app import create_app

    with pytest.raises(ValueError, match="token"):
        create_app(data_dir=str(tmp_path), host="0.0.0.0")
    app = create_app(data_dir=str(tmp_path), host="0.0.0.0", token="s3cret", workers=1)
    with TestClient(app) as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/inspections").status_code == 401
        assert c.get("/api/inspections", headers={"Authorization": "Bearer s3cret"}).status_code == 200


def test_batch_of_scans_against_one_cad(client):
    scan = (SAMPLES / "scans" / "featuretype_scan.ply").read_bytes()
    files = [
        ("cad", ("featuretype.STL", (SAMPLES / "cad" / "featuretype.STL").read_bytes())),
        ("scans", ("a.ply", scan)),
        ("scans", ("b.ply", scan)),
    ]
    r = client.post("/api/batches", files=files, data={"tolerance": "0.05"})
    assert r.status_code == 202, r.text
    batch = r.json()
    assert len(batch["jobs"]) == 2
    deadline = time.time() + 240
    while time.time() < deadline:
        b = client.get(f"/api/batches/{batch['id']}").json()
        if b["status"] != "running":
            break
        time.sleep(0.5)
    assert b["status"] == "done" and b["verdicts"] == {"pass": 2, "fail": 0}
    assert {j["id"] for j in b["jobs"]} == set(batch["jobs"])
    assert client.get("/api/batches/nope").status_code == 404
    assert client.post("/api/batches", files=files[:1], data={"tolerance": "0.05"}).status_code == 422


def test_stitch_job_places_both_scans_and_serves_the_files(client):
    files = [("scans", (nm, (BUNNY / nm).read_bytes())) for nm in ("bun000.ply", "bun045.ply")]
    r = client.post("/api/stitches", files=files, data={"fuse": "none"})
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/stitches/{r.json()['id']}")
    assert job["status"] == "done" and job["result"]["status"] == "ok", job
    assert set(job["result"]["poses"]) == {"bun000.ply", "bun045.ply"}  # reported by the uploaded names
    poses = client.get(f"/api/stitches/{job['id']}/poses.json")
    assert poses.status_code == 200 and poses.json()["world"] == "bun000.ply"
    assert client.get(f"/api/stitches/{job['id']}/fused.ply").status_code == 409  # --fuse none: no mesh
    assert client.post("/api/stitches", files=files[:1]).status_code == 422


def test_alignment_with_init_and_save_aligned_serves_the_moved_source(client):
    import numpy as np

    from scanqc.registration import load_points
    from scanqc.registration.transforms import invert, read_stanford_conf

    conf = read_stanford_conf(str(BUNNY / "bun.conf"))
    T = invert(conf["bun000.ply"]) @ conf["bun045.ply"]  # the ground truth: refine only
    init = "\n".join(" ".join(f"{v:.12g}" for v in row) for row in T)
    files = {
        "source": ("a.ply", (BUNNY / "bun045.ply").read_bytes()),
        "target": ("b.ply", (BUNNY / "bun000.ply").read_bytes()),
        "init": ("T.txt", init.encode()),
    }
    r = client.post("/api/alignments", files=files, data={"save_aligned": "true", "kernel": "huber", "seed": "3"})
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/alignments/{r.json()['id']}")
    assert job["status"] == "done" and job["result"]["status"] == "ok", job
    assert job["result"]["diagnostics"]["global_skipped"] and job["result"]["diagnostics"]["seed"] == 3
    ply = client.get(f"/api/alignments/{job['id']}/aligned.ply")
    assert ply.status_code == 200 and ply.content[:3] == b"ply"
    n = len(load_points(BUNNY / "bun045.ply").points)
    assert f"element vertex {n}".encode() in ply.content[:400]
    bad = dict(files, init=("T.txt", b"not a matrix"))
    assert client.post("/api/alignments", files=bad).status_code == 422
    assert np.allclose(job["result"]["T_target_source"], T, atol=0.01)


def test_inspection_of_a_step_part_gives_its_features_and_gdt(client, tmp_path):
    """The API's job result holds the same features / gdt / dimensions as the CLI's --json."""
    import open3d as o3d

    from scanqc.registration import load_mesh

    from .partscan import sample

    cad = SAMPLES / "cad" / "nist_pmi" / "nist_ctc_01_asme1_ap242.stp"
    P, _ = sample(load_mesh(cad), 40_000, seed=3)
    scan = tmp_path / "ctc01.ply"
    o3d.io.write_point_cloud(str(scan), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P)))
    r = client.post(
        "/api/inspections",
        files=_files(scan, cad),
        data={"tolerance": "0.1", "scan_units": "mm", "decision_rule": "iso14253", "section": ["z=-25", "x=0"]},
    )
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/inspections/{r.json()['id']}")
    assert job["status"] == "done", job
    res = job["result"]
    assert len(res["gdt"]) == 6 and res["decision_rule"] == "iso14253"
    assert {g["kind"] for g in res["gdt"]} >= {"flatness", "position", "perpendicularity"}
    assert any(f["type"] == "cylinder" and f["measured"] for f in res["features"])
    assert [c["name"] for c in res["sections"]] == ["z=-25", "x=0"] and res["sections"][0]["n_points"] > 0


def _zip_of(folder, *, prefix="seq/", extra=()):
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                z.write(p, prefix + p.relative_to(folder).as_posix())
        for name, data in extra:
            z.writestr(name, data)
    return buf.getvalue()


def test_rgbd_job_from_a_zip_serves_poses_trajectory_and_mesh(client):
    from .test_rgbd import REDWOOD

    r = client.post("/api/rgbd", files={"sequence": ("living.zip", _zip_of(REDWOOD))}, data={"voxel": "0.02"})
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/rgbd/{r.json()['id']}")
    assert job["status"] == "done" and job["result"]["status"] == "ok", job
    assert len(job["result"]["poses"]) == 5 and job["result"]["poses"][0][0][0] == 1.0
    log = client.get(f"/api/rgbd/{job['id']}/trajectory.log")
    assert log.status_code == 200 and log.text.startswith("0 0 1")
    assert client.get(f"/api/rgbd/{job['id']}/fused.ply").content[:3] == b"ply"


def test_rgbd_zip_that_leaves_its_folder_or_holds_no_sequence_fails_with_the_reason(client):
    from .test_rgbd import REDWOOD

    evil = _zip_of(REDWOOD, extra=[("../../escape.txt", b"x")])
    job = _wait(client, f"/api/rgbd/{client.post('/api/rgbd', files={'sequence': ('e.zip', evil)}).json()['id']}")
    assert job["status"] == "failed" and "leave its folder" in job["error"]
    empty = _zip_of(REDWOOD / "color")
    job = _wait(client, f"/api/rgbd/{client.post('/api/rgbd', files={'sequence': ('c.zip', empty)}).json()['id']}")
    assert job["status"] == "failed" and "no RGB-D sequence" in job["error"]
    assert client.post("/api/rgbd", files={"sequence": ("x.tar", b"abc")}).status_code == 415


def test_stitch_job_takes_one_e57_of_several_scans(client, tmp_path):
    from scanqc.registration import load_points
    from scanqc.registration.transforms import read_stanford_conf

    from .test_scanner_formats import write_e57

    poses = read_stanford_conf(str(BUNNY / "bun.conf"))
    write_e57(
        tmp_path / "two.e57",
        [(load_points(BUNNY / f"{n}.ply").points, poses[f"{n}.ply"], None) for n in ("bun000", "bun045")],
    )
    r = client.post(
        "/api/stitches", files=[("scans", ("two.e57", (tmp_path / "two.e57").read_bytes()))], data={"fuse": "none"}
    )
    assert r.status_code == 202, r.text
    job = _wait(client, f"/api/stitches/{r.json()['id']}")
    assert job["status"] == "done" and job["result"]["status"] == "ok", job
    assert set(job["result"]["poses"]) == {"two.e57#Scan 0", "two.e57#Scan 1"}


def test_plans_over_http_keep_every_inspection_and_give_its_trends(client, tmp_path):
    import json as _json

    from .conftest import SAMPLES

    scan, cad = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"
    plan = {"name": "http line", "version": 2, "cad": "ignored.stl", "options": {"tolerance": 0.01, "features": False}}
    bad = client.post(
        "/api/plans",
        files=[
            ("plan", ("p.json", _json.dumps({**plan, "options": {"tolerence": 1}}).encode())),
            ("cad", ("c.stl", cad.read_bytes())),
        ],
    )
    assert bad.status_code == 422 and "tolerence" in bad.text
    r = client.post(
        "/api/plans", files=[("plan", ("p.json", _json.dumps(plan).encode())), ("cad", ("c.stl", cad.read_bytes()))]
    )
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    assert client.get(f"/api/plans/{pid}").json()["version"] == 2
    assert pid in {p["id"] for p in client.get("/api/plans").json()["plans"]}
    assert client.get(f"/api/plans/{pid}/trends").status_code == 404  # no results yet
    refused = client.post(
        "/api/inspections", files={"scan": ("s.ply", scan.read_bytes())}, data={"plan": pid, "tolerance": "0.5"}
    )
    assert refused.status_code == 422 and "tolerance" in refused.text  # the plan fixes it
    for part in ("A-1", "A-2"):
        r = client.post(
            "/api/inspections", files={"scan": ("s.ply", scan.read_bytes())}, data={"plan": pid, "part": part}
        )
        assert r.status_code == 202, r.text
        job = _wait(client, f"/api/inspections/{r.json()['id']}")
        assert job["status"] == "done" and job["result"]["plan"]["name"] == "http line", job
    res = client.get(f"/api/plans/{pid}/results").json()
    assert [p["part"] for p in res["parts"]] == ["A-1", "A-2"] and all(p["plan_version"] == 2 for p in res["parts"])
    assert len(res["characteristics"]["deviation mean"]["values"]) == 2
    t = client.get(f"/api/plans/{pid}/trends").json()
    assert {c["name"] for c in t["characteristics"]} >= {"deviation mean", "within tolerance %"}
    assert client.get("/api/plans/0123456789ab/results").status_code == 404


def _crash_with(db: str, job_id: str, folder: str, paths: list, params: dict) -> None:
    """A job body that dies the way a native library's fault kills a worker (run in a spawned worker)."""
    import os
    import signal

    from scanqc.app.api.db import update

    update(db, job_id, status="running", stage="running")
    os.kill(os.getpid(), getattr(signal, params["signal"]))


@pytest.mark.parametrize(("sig", "words"), [("SIGSEGV", "crashed: SIGSEGV"), ("SIGKILL", "SIGKILL: the out-of-memory")])
def test_a_dead_workers_job_names_the_signal(tmp_path, sig, words):
    """A crash is not an out-of-memory kill: the failed job says which signal ended its worker."""
    from scanqc.app.api.jobs import JobStore

    s = JobStore(tmp_path, workers=1)
    try:
        job_id = s.create("inspection", {})
        s.submit(job_id, _crash_with, [], {"signal": sig})
        deadline = time.time() + 120
        while (job := s.get(job_id))["status"] not in ("failed", "done"):
            assert time.time() < deadline, job
            time.sleep(0.2)
        assert job["status"] == "failed" and "worker stopped" in job["error"] and words in job["error"], job
        assert s.pool_state()["replaced"] >= 1
    finally:
        s.close()


def test_failed_jobs_speak_of_the_clients_files_never_of_the_servers_folders(client):
    """A malformed upload's error names the upload's field and file name; a zip without an RGB-D layout is refused
    from its member list (nothing inflated) and named by the client's zip name and its member folders."""
    data_dir = str(client.app.state.store.job_dir("x").parents[1])
    r = client.post(
        "/api/inspections",
        files={
            "scan": ("part7.ply", b"ply\nformat ascii 1.0\nelement vertex 10\nend_header\n1 2"),
            "cad": ("cad.stl", (SAMPLES / "cad" / "featuretype.STL").read_bytes()),
        },
        data={"tolerance": "0.01"},
    )
    job = _wait(client, f"/api/inspections/{r.json()['id']}")
    assert job["status"] == "failed" and "scan (part7.ply)" in job["error"] and data_dir not in job["error"], job
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("seq/depth/0001.png", b"x" * 10)
        zf.writestr("seq/notes.txt", b"no camera, no colour")
    r = client.post("/api/rgbd", files={"sequence": ("scans-monday.zip", buf.getvalue())})
    job = _wait(client, f"/api/rgbd/{r.json()['id']}")
    assert job["status"] == "failed" and data_dir not in job["error"], job
    assert "sequence (scans-monday.zip)" in job["error"] and "seq/: depth/ images but no camera JSON" in job["error"]
    assert not (client.app.state.store.job_dir(job["id"]) / "sequence").exists()  # refused before inflating
