"""Our parallel numba kernels from several threads of one process (two UI tabs inspecting, the UI's
warm-up beside a tab's job, the CSV written on a thread beside a measurement): numba's workqueue
layer aborts a process that launches two at once, so the library takes them one at a time. Run in a
child process: the failure is an abort."""

from __future__ import annotations

import subprocess
import sys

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


def test_threads_measuring_and_writing_at_once_neither_abort_nor_change_the_answers():
    p = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "same answers from every thread" in p.stdout
