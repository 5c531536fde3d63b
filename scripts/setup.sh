#!/usr/bin/env bash
# Set up ScanQC on a fresh Debian machine: system libraries, a virtual environment in .venv,
# the package with its test extra. Safe to re-run (skips what is already there).
set -euo pipefail
cd "$(dirname "$0")/.."

# open3d needs libusb-1.0 at import time ("libusb-1.0.so.0: cannot open shared object file")
if ! ldconfig -p 2>/dev/null | grep -q "libusb-1.0.so.0"; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    echo "setup: installing Debian package libusb-1.0-0" >&2
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv" >&2
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
echo "setup: installing scanqc[test] (first time: a few minutes, open3d is large)" >&2
.venv/bin/python -m pip install -q -c constraints.txt -e ".[test]"
