"""REST API (FastAPI): inspection and alignment as jobs. Started beside the UI by `scanqc serve`
and alone by `scanqc api`."""

from __future__ import annotations


def create_app(**settings):
    """The FastAPI application (lazy import: `scanqc --help` stays fast)."""
    from scanqc.app.api.app import build

    return build(**settings)
