"""Our parallel numba kernels from several threads of one process (two UI tabs inspecting, the UI's
warm-up beside a tab's job, the CSV written on a thread beside a measurement), on the threading layer
the library picks (OpenMP's) and on numba's workqueue (its fallback, which aborts a process that launches
two at once, so the library takes them one at a time). Run in a child process: the failure is an abort."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .conftest import ROOT, SAMPLES

CODE = f"""
import threading
import numpy as np
from scanqc.registration import load_mesh
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.io._fixed import format_rows

surface = Surface(load_mesh({str(SAMPLES / "cad" / "featuretype.STL")!r}))
P = np.random.default_rng(0).random((300_000, 3)) * 50.0
one = surface.signed_distance(P).signed
out, rows = [], format_rows(P[:50_000])
def measure():
    for _ in range(3):
        out.append(surface.signed_distance(P).signed)
def write():
    for _ in range(6):
        out.append(format_rows(P[:50_000]))
threads = [threading.Thread(target=measure), threading.Thread(target=measure), threading.Thread(target=write)]
[t.start() for t in threads]
[t.join() for t in threads]
fields = [o for o in out if o.dtype != np.uint8]
texts = [o for o in out if o.dtype == np.uint8]
assert len(fields) == 6 and all(np.array_equal(f, one) for f in fields)
assert len(texts) == 6 and all(np.array_equal(t, rows) for t in texts)
print("same answers from every thread")
"""


@pytest.mark.parametrize("layer", [None, "workqueue"])
def test_threads_measuring_and_writing_at_once_neither_abort_nor_change_the_answers(layer):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    if layer:
        env["NUMBA_THREADING_LAYER"] = layer
    code = CODE + "\nimport numba; print('layer', numba.threading_layer())"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "same answers from every thread" in p.stdout
    assert f"layer {layer or 'omp'}" in p.stdout
