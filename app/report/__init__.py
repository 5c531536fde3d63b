"""Inspection outputs: deviations.csv, deviation.ply, summary.json, report.html, report.pdf."""

from .writers import write_all  # noqa: F401
