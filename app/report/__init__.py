"""Inspection outputs: deviations.csv, deviation.ply, summary.json, report.html and report.pdf, with the
figures (colour map, colour bar, histogram) that the web UI shares; stitch outputs are :mod:`scanqc.app.stitch_out`."""

from scanqc.app.report.writers import write_all  # noqa: F401
