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


SIDE = f"""
import threading
import numpy as np
from scanqc.registration import load_points
from scanqc.registration.inspection import m3c2
from scanqc.registration.kernels import cache

A, B = (load_points({str(SAMPLES / "bunny")!r} + f"/{{n}}.ply").points for n in ("bun000", "bun045"))
alone = [m3c2._measured(P, 0.0064, 1000) for P in (A, B)]  # one after the other, on this thread
gR, gC, spacings = m3c2.epoch_grids(A, B, 0.0032)
assert spacings == (alone[0][1], alone[1][1])
for g, (h, _) in zip((gR, gC), alone):
    assert all(np.array_equal(getattr(g, k), getattr(h, k)) for k in ("points", "order", "keys", "first", "octs"))
out = []
def compare():
    for _ in range(3):
        out.append(m3c2.epoch_grids(A, B, 0.0032)[2])
threads = [threading.Thread(target=compare) for _ in range(3)]
[t.start() for t in threads]
[t.join() for t in threads]
assert len(out) == 9 and all(o == spacings for o in out)
try:
    cache.side_by_side(lambda: 1, lambda: 1 / 0)
    raise SystemExit("the second's error was lost")
except ZeroDivisionError:
    pass
ids = cache.side_by_side(threading.get_ident, threading.get_ident)
import numba
numba.set_num_threads(1)  # one thread asked for: one after the other
assert len(set(cache.side_by_side(threading.get_ident, threading.get_ident))) == 1
print("same grids side by side", "on two threads" if ids[0] != ids[1] else "on one thread")
"""


@pytest.mark.parametrize("layer", [None, "workqueue"])
def test_epoch_grids_side_by_side_are_the_grids_one_after_the_other(layer):
    """The two epochs' grids and spacings built at once (one thread each, OpenMP's layer) are those built one
    after the other, from several threads at once too; on the workqueue they are built one after the other."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    if layer:
        env["NUMBA_THREADING_LAYER"] = layer
    p = subprocess.run([sys.executable, "-c", SIDE], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert f"same grids side by side on {'one thread' if layer else 'two threads'}" in p.stdout
