"""Batches on Ray: the same results as the local engine, and a worker killed mid-batch costs no part
(Ray retries its task; every scan comes back once)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from .conftest import BUNNY, SAMPLES
from .test_cli import scanqc

pytestmark = pytest.mark.slow  # Ray clusters and killed workers

ray = pytest.importorskip("ray")
SCAN = SAMPLES / "scans" / "featuretype_scan.ply"
CAD = SAMPLES / "cad" / "featuretype.STEP"


def _copies(tmp_path, n):
    out = []
    for k in range(n):
        p = tmp_path / f"part{k}.ply"
        p.write_bytes(SCAN.read_bytes())
        out.append(p)
    return out


def test_ray_and_local_give_the_same_results(tmp_path):
    scans = _copies(tmp_path, 2)
    runs = {}
    for engine in ("local", "ray"):
        p = scanqc("inspect-batch", CAD, *scans, "--tolerance", "0.01", "--engine", engine, "--json", "-q", timeout=900)
        assert p.returncode in (0, 1), p.stderr
        runs[engine] = json.loads(p.stdout)
    assert runs["ray"]["engine"] == "ray" and runs["ray"]["workers"] >= 1 and runs["local"]["engine"] == "local"
    for a, b in zip(runs["local"]["parts"], runs["ray"]["parts"]):
        assert a["scan"] == b["scan"] and a["status"] == b["status"] == "ok" and a["verdict"] == b["verdict"]
        for k, v in a["stats"].items():
            assert b["stats"][k] == pytest.approx(v, abs=1e-9), k


def _worker_pids(name: str = "ray::part_outcome") -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout.splitlines()[1:]
    return [int(line.split(None, 1)[0]) for line in out if name in line]


def test_a_worker_killed_during_a_batch_loses_no_part(tmp_path):
    scans = _copies(tmp_path, 4)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "scanqc.app.cli",
            "inspect-batch",
            str(CAD),
            *map(str, scans),
            "--tolerance",
            "0.01",
            "--engine",
            "ray",
            "--json",
            "-q",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=BUNNY.parents[1],
    )
    killed = None
    deadline = time.time() + 300
    while killed is None and proc.poll() is None and time.time() < deadline:
        pids = _worker_pids()  # a worker is running an inspection: kill it as a dying node would go
        if pids:
            os.kill(pids[0], signal.SIGKILL)
            killed = pids[0]
        time.sleep(0.2)
    out, err = proc.communicate(timeout=900)
    assert killed is not None, "no worker was seen running a part"
    assert proc.returncode in (0, 1), err
    d = json.loads(out)
    assert sorted(p["scan"] for p in d["parts"]) == sorted(map(str, scans))  # every scan once
    assert all(p["status"] == "ok" for p in d["parts"]), [p["reason"] for p in d["parts"]]
    means = {p["stats"]["mean"] for p in d["parts"]}
    assert len(means) == 1 or np.ptp(list(means)) < 1e-9  # the retried part is the same inspection


def test_the_api_runs_its_jobs_on_ray(tmp_path):
    from fastapi.testclient import TestClient

    from scanqc.app.api.app import create_app

    from .test_api import _wait

    app = create_app(data_dir=str(tmp_path / "api"), engine="ray")
    with TestClient(app) as c:
        h = c.get("/api/health").json()
        assert h["pool"]["engine"] == "ray" and h["pool"]["workers"] >= 1
        files = {
            "scan": ("s.ply", SCAN.read_bytes()),
            "cad": ("c.stl", (SAMPLES / "cad" / "featuretype.STL").read_bytes()),
        }
        r = c.post("/api/inspections", files=files, data={"tolerance": "0.01", "features": "false"})
        assert r.status_code == 202, r.text
        job = _wait(c, f"/api/inspections/{r.json()['id']}")
        assert job["status"] == "done" and job["result"]["status"] == "ok", job
        assert c.get(f"/api/inspections/{job['id']}/summary.json").status_code == 200


def test_api_jobs_shipped_through_the_object_store(tmp_path):
    """--ray-ship: the uploads go to the task through Ray's object store and the job's files come back the
    same way (a node without the server's disk): the job ends done and its report is served."""
    from fastapi.testclient import TestClient

    from scanqc.app.api.app import create_app

    from .test_api import _wait

    app = create_app(data_dir=str(tmp_path / "api"), engine="ray", ray_ship=True)
    with TestClient(app) as c:
        files = {
            "scan": ("s.ply", SCAN.read_bytes()),
            "cad": ("c.stl", (SAMPLES / "cad" / "featuretype.STL").read_bytes()),
        }
        r = c.post("/api/inspections", files=files, data={"tolerance": "0.01", "features": "false"})
        assert r.status_code == 202, r.text
        job = _wait(c, f"/api/inspections/{r.json()['id']}")
        assert job["status"] == "done" and job["result"]["status"] == "ok", job
        pdf = c.get(f"/api/inspections/{job['id']}/report.pdf")
        assert pdf.status_code == 200 and pdf.content[:4] == b"%PDF"
        assert c.get(f"/api/inspections/{job['id']}/deviations.csv").text.startswith("x,y,z,deviation")
