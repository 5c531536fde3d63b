#!/usr/bin/env bash
# Type-check the library's public API with mypy (configured in pyproject.toml): the modules that
# scanqc.registration exports from. mypy cannot follow the package-dir mapping, so the import names
# are laid out as links first (scripts/pkgnames.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/pkgnames.sh
PY=${PYTHON:-.venv/bin/python}
exec "$PY" -m mypy \
    -m scanqc.registration \
    -m scanqc.registration.config \
    -m scanqc.registration.errors \
    -m scanqc.registration.geometry \
    -m scanqc.registration.result \
    -m scanqc.registration.transforms \
    -m scanqc.registration.pairwise.verify \
    -m scanqc.registration.io \
    -m scanqc.registration.pairwise.pipeline \
    -m scanqc.registration.pairwise.result \
    -m scanqc.registration.inspection.config \
    -m scanqc.registration.inspection.pipeline \
    -m scanqc.registration.inspection.statistics \
    -m scanqc.registration.inspection.symmetry \
    -m scanqc.registration.multiview.stitch \
    -m scanqc.registration.multiview.results \
    -m scanqc.registration.fit.shapes \
    -m scanqc.registration.inspection.comparison \
    -m scanqc.registration.inspection.compare \
    -m scanqc.registration.sequence.trajectory \
    -m scanqc.registration.sequence.odometry \
    -m scanqc.registration.sequence.deskew \
    -m scanqc.registration.sequence.posegraph \
    -m scanqc.registration.sequence.spill \
    "$@"
