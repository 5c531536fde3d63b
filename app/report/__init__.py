"""Inspection outputs: deviations.csv, deviation.ply, summary.json, report.html, report.pdf."""

from scanqc.app.report.writers import write_all  # noqa: F401
