"""FastAPI application: health now; the job endpoints follow (issue 6)."""

from __future__ import annotations

from fastapi import FastAPI


def build(**settings) -> FastAPI:
    from registration import __version__

    api = FastAPI(title="ScanQC API", version=__version__, docs_url="/docs")

    @api.get("/api/health")
    def health() -> dict:
        return {"status": "ok", "version": __version__}

    return api
