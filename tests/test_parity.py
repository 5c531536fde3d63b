"""The CLI and the REST API take the same options: every option of `scanqc align`, `inspect`,
`inspect-batch` and `stitch` is a field of the matching endpoint (same name, `-` as `_`), with the
same default, and a bad value gets the same error text from both."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fastapi.testclient import TestClient
from typer.main import get_command

from scanqc.app.api.app import create_app
from scanqc.app.cli import app as cli_app

from .conftest import BUNNY, ROOT

PAIRS = {
    "align": "/api/alignments",
    "inspect": "/api/inspections",
    "inspect-batch": "/api/batches",
    "stitch": "/api/stitches",
}
# Terminal-only choices: the API always answers JSON, always keeps the output files (served per job)
# and shows progress in the job object.
TERMINAL_ONLY = {"json", "quiet", "out"}
FILE_VALUED = {"init", "save_aligned", "plan"}  # a path on the command line, an upload (or a flag, or an id) in the API
# the results store's folder (the API keeps its results in its data folder) and the batch engine (the
# API's batches run on its own worker pool; `scanqc api --engine ray` is not built yet: issue 14 is open)
CLI_ONLY = {"db", "engine", "ray_address"}


@pytest.fixture(scope="module")
def api(tmp_path_factory):
    return create_app(data_dir=str(tmp_path_factory.mktemp("parity")), workers=1)


def cli_fields(command: str) -> dict:
    """Field name -> default of every argument and option of a CLI command."""
    out = {}
    for p in get_command(cli_app).commands[command].params:
        longs = [o for o in p.opts if o.startswith("--")]
        name = (longs[0][2:] if longs else p.name).replace("-", "_")
        out[name] = p.default
    return out


def api_fields(api, path: str) -> dict:
    """Field name -> default of the multipart body of POST ``path`` (resolving the body schema)."""
    schema = api.openapi()
    body = schema["paths"][path]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
    if "$ref" in body:
        body = schema["components"]["schemas"][body["$ref"].rsplit("/", 1)[-1]]
    return {k: v.get("default") for k, v in body["properties"].items()}


@pytest.mark.parametrize("command", sorted(PAIRS))
def test_every_cli_option_is_an_api_field_with_the_same_default(api, command):
    cli, web = cli_fields(command), api_fields(api, PAIRS[command])
    shared = set(cli) - TERMINAL_ONLY - CLI_ONLY
    assert shared <= set(web), f"{command}: missing from {PAIRS[command]}: {sorted(shared - set(web))}"
    assert set(web) <= set(cli), f"{PAIRS[command]}: not a {command} option: {sorted(set(web) - set(cli))}"
    for name in shared - FILE_VALUED:
        assert cli[name] == web[name], f"{command} {name}: CLI default {cli[name]!r}, API default {web[name]!r}"


@pytest.mark.parametrize(
    "field,value,cli_args",
    [
        ("trim", "2", ["align", str(BUNNY / "bun045.ply"), str(BUNNY / "bun000.ply"), "--trim", "2"]),
        ("voxel", "-1", ["align", str(BUNNY / "bun045.ply"), str(BUNNY / "bun000.ply"), "--voxel", "-1"]),
    ],
)
def test_a_bad_value_gets_the_same_error_text(api, field, value, cli_args):
    with TestClient(api) as c:
        files = {
            "source": ("a.ply", (BUNNY / "bun045.ply").read_bytes()),
            "target": ("b.ply", (BUNNY / "bun000.ply").read_bytes()),
        }
        r = c.post("/api/alignments", files=files, data={field: value})
    assert r.status_code == 422
    p = subprocess.run([sys.executable, "-m", "scanqc.app.cli", *cli_args], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2
    assert p.stderr.strip() == f"error: {r.json()['detail']}", (p.stderr, r.json())
    assert field in r.json()["detail"]


def test_an_inspection_without_a_tolerance_is_refused_alike(api):
    from .conftest import SAMPLES

    scan, cad = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"
    with TestClient(api) as c:
        r = c.post(
            "/api/inspections", files={"scan": (scan.name, scan.read_bytes()), "cad": (cad.name, cad.read_bytes())}
        )
    p = subprocess.run(
        [sys.executable, "-m", "scanqc.app.cli", "inspect", str(scan), str(cad)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.status_code == 422 and p.returncode == 2
    assert p.stderr.strip() == f"error: {r.json()['detail']}" and "tolerance" in r.json()["detail"]


def test_the_command_lines_switches_are_fields_and_a_field_the_api_lacks_is_refused(api):
    """``--no-csv`` / ``--no-features`` are ``csv=false`` / ``features=false`` (and do what they say); a field no
    endpoint takes (``no_csv``, a typo) is a 422 naming it, never silently the default."""
    import time

    from .conftest import SAMPLES

    scan, cad = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"
    files = {"scan": (scan.name, scan.read_bytes()), "cad": (cad.name, cad.read_bytes())}
    with TestClient(api) as c:
        r = c.post("/api/inspections", files=files, data={"tolerance": "0.004", "no_csv": "true"})
        assert r.status_code == 422 and "no_csv" in r.json()["detail"] and "csv=false" in r.json()["detail"]
        r = c.post("/api/inspections", files=files, data={"tolerance": "0.004", "tolerence": "0.1"})
        assert r.status_code == 422 and "tolerence: not a field" in r.json()["detail"]
        src = {"source": ("a.ply", (BUNNY / "bun045.ply").read_bytes()), "target": ("b.ply", b"x")}
        assert c.post("/api/alignments", files=src, data={"voxl": "1"}).status_code == 422
        data = {"tolerance": "0.004", "scan_units": "inch", "cad_units": "inch", "csv": "false", "features": "false"}
        job_id = c.post("/api/inspections", files=files, data=data).json()["id"]
        deadline = time.time() + 300
        while (job := c.get(f"/api/inspections/{job_id}").json())["status"] not in ("done", "failed"):
            assert time.time() < deadline, job
            time.sleep(0.5)
        assert job["status"] == "done", job
        assert job["result"]["features"] == [] and job["result"]["stats"]["n"] == 52787
        assert c.get(f"/api/inspections/{job_id}/deviations.csv").status_code == 409  # not produced
        assert c.get(f"/api/inspections/{job_id}/deviation.ply").status_code == 200
