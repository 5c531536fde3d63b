#!/usr/bin/env bash
# The reference tools whose pins could conflict with ours, in their own environment (.refenv): py4dgeo (M3C2,
# bench/compare.py) and KISS-ICP (bench/odometry.py). CloudCompare is the Debian package `cloudcompare`.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .refenv
.refenv/bin/pip install -q py4dgeo==1.2.0 kiss-icp==1.3.0
.refenv/bin/python -c "import py4dgeo; print('py4dgeo', py4dgeo.__version__)"
