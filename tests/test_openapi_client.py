"""A client generated from /openapi.json by openapi-python-client (the tool users reach for) runs a
whole inspection: typed request, typed job object and result, and the binary report downloads.

The generator lives in its own environment (``.venv-openapi``, made by scripts/setup.sh): its pins
(typer, httpx) conflict with ScanQC's. Its documented ``content_type_overrides`` maps the report
media types (application/pdf, text/csv, text/html) to bytes, as the generator reads only
application/octet-stream as bytes."""

from __future__ import annotations

import importlib
import json
import shutil
import subprocess
import sys
import time

import pytest
from fastapi.testclient import TestClient

from .conftest import ROOT, SAMPLES

pytestmark = pytest.mark.slow  # generates and runs a client in its own environment

GENERATOR = ROOT / ".venv-openapi" / "bin" / "openapi-python-client"
CONFIG = """post_hooks: []
project_name_override: scanqc_client
package_name_override: scanqc_client
content_type_overrides:
  application/pdf: application/octet-stream
  text/csv: application/octet-stream
  text/html: application/octet-stream
"""


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    from scanqc.app.api.app import create_app

    exe = str(GENERATOR) if GENERATOR.exists() else shutil.which("openapi-python-client")
    assert exe, "openapi-python-client is not installed: run scripts/setup.sh"
    d = tmp_path_factory.mktemp("client")
    app = create_app(data_dir=str(d / "data"), workers=1)
    (d / "openapi.json").write_text(json.dumps(app.openapi()))
    (d / "config.yaml").write_text(CONFIG)
    p = subprocess.run(
        [
            exe,
            "generate",
            "--path",
            str(d / "openapi.json"),
            "--meta",
            "none",
            "--output-path",
            str(d / "scanqc_client"),
            "--config",
            str(d / "config.yaml"),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Warning" not in p.stdout + p.stderr, p.stdout + p.stderr  # every endpoint made it into the client
    sys.path.insert(0, str(d))
    try:
        yield importlib.import_module("scanqc_client"), app
    finally:
        sys.path.remove(str(d))
        for m in [m for m in sys.modules if m == "scanqc_client" or m.startswith("scanqc_client.")]:
            del sys.modules[m]


def test_generated_client_runs_an_inspection_and_downloads_the_reports(generated):
    pkg, app = generated
    from scanqc_client import Client
    from scanqc_client.api.inspections import (
        create_inspection,
        get_inspection,
        get_inspection_deviations_csv,
        get_inspection_report_pdf,
    )
    from scanqc_client.models import BodyCreateInspection, InspectionJob
    from scanqc_client.types import File

    scan, cad = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"
    with TestClient(app) as http:
        client = Client(base_url="http://testserver")
        client.set_httpx_client(http)
        body = BodyCreateInspection(
            scan=File(payload=scan.read_bytes(), file_name=scan.name),
            cad=File(payload=cad.read_bytes(), file_name=cad.name),
            tolerance=0.004,
            scan_units="inch",
            cad_units="inch",
        )
        created = create_inspection.sync(client=client, body=body)
        assert created is not None and created.id, created
        deadline = time.time() + 300
        job = get_inspection.sync(job_id=created.id, client=client)
        while job.status.value in ("queued", "running") and time.time() < deadline:
            time.sleep(0.5)
            job = get_inspection.sync(job_id=created.id, client=client)
        assert isinstance(job, InspectionJob) and job.status.value == "done", job
        assert job.result.verdict.value == "fail" and job.result.stats.n == 52787  # typed, not a dict
        assert 0 < job.result.stats.within_tolerance_pct < 100
        pdf = get_inspection_report_pdf.sync(job_id=created.id, client=client)
        assert pdf.payload.read(4) == b"%PDF"
        csv = get_inspection_deviations_csv.sync(job_id=created.id, client=client)
        assert csv.payload.read().decode().splitlines()[0] == "x,y,z,deviation"
