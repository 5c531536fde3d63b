#!/usr/bin/env bash
# Set up ScanQC on a fresh Debian machine: system libraries, a virtual environment in .venv,
# the package with its test extra. Safe to re-run (skips what is already there).
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages: libusb-1.0-0 (open3d cannot be imported without it), poppler-utils (the tests
# read and render the PDF report), cloudcompare (the deviation cross-check and bench/deviation.py),
# chromium (the real-browser UI tests drive it through playwright; never `playwright install`), gcc (the C kernels),
# libgomp1 (the threads of the compiled kernels: GNU OpenMP; without it numba's slower workqueue serves)
need=()
ldconfig -p 2>/dev/null | grep -q "libusb-1.0.so.0" || need+=(libusb-1.0-0)
command -v pdftotext >/dev/null || need+=(poppler-utils)
command -v CloudCompare >/dev/null || need+=(cloudcompare)
command -v chromium >/dev/null || need+=(chromium)
ldconfig -p 2>/dev/null | grep -q "libgomp.so.1" || need+=(libgomp1)
command -v cc >/dev/null || need+=(gcc)  # the C kernels (registration/kernels/native); without it numpy serves, slower
if [ ${#need[@]} -gt 0 ]; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    echo "setup: installing Debian packages: ${need[*]}" >&2
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv" >&2
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
echo "setup: installing scanqc[test,dev,docs] (first time: a few minutes, open3d is large)" >&2
.venv/bin/python -m pip install -q -c constraints.txt -e ".[test,dev,docs]"
# compile the numba kernels once, now, into the kernels' __pycache__ folders (no command pays the compile later;
# a read-only copy of the package finds these files too: registration/kernels/cache.py)
.venv/bin/python -m scanqc.registration.warm >/dev/null
# the C kernels (registration/kernels/native: FPFH), loaded through ctypes; without a compiler numpy does the same, slower
.venv/bin/python -m scanqc.registration.kernels.native >/dev/null || true
# and the package's bytecode, as pip compiles an installed wheel's: an editable install is not compiled,
# and where PYTHONDONTWRITEBYTECODE is set (this machine) every command would compile its ~80 modules
# again (0.15 s of each start, measured); a module edited later is recompiled in memory as usual
.venv/bin/python -m compileall -q app registration >/dev/null
# the import names as links for mypy and mkdocstrings, which read sources by path and cannot follow the mapping
bash scripts/pkgnames.sh
# openapi-python-client generates the API client that tests/test_openapi_client.py runs; its own pins
# (typer, httpx) conflict with ScanQC's, so it lives in its own environment
if [ ! -x .venv-openapi/bin/openapi-python-client ]; then
    echo "setup: installing openapi-python-client in .venv-openapi (for the generated-client test)" >&2
    "$PY" -m venv .venv-openapi
    .venv-openapi/bin/python -m pip install -q openapi-python-client==0.29.1
fi
