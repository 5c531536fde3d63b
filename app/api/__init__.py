"""REST API (FastAPI): inspections, alignments, stitches, RGB-D sequences and plans as jobs in worker
processes. Started beside the UI by `scanqc serve` and alone by `scanqc api`; the application is
:func:`.app.create_app`."""
