"""Property-based fuzzing of the REST API from its own OpenAPI schema (schemathesis): whatever the
generated request, the answer is never a 5xx."""

from __future__ import annotations

import tempfile

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from scanqc.app.api.app import create_app

pytestmark = pytest.mark.slow  # schemathesis over every endpoint

APP = create_app(data_dir=tempfile.mkdtemp(prefix="scanqc-fuzz-"), max_upload_mb=2, workers=1, max_pending=3)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    response = case.call()
    assert response.status_code < 500, (
        f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:300]}"
    )
