"""Run py4dgeo's M3C2 in its own environment (.refenv: `bash bench/setup_refs.sh`) on arrays saved by
bench/compare.py: ref.npy, cmp.npy, core.npy and params.json in a folder; writes py4dgeo.npz and the seconds
its M3C2 took (trees, normals and distances; not the loading; the median of ``repeat`` runs) to py4dgeo.json."""

import json
import sys
import time
from pathlib import Path

import numpy as np
import py4dgeo

d = Path(sys.argv[1])
p = json.loads((d / "params.json").read_text())
ref, cmp_, core = (np.load(d / f"{n}.npy") for n in ("ref", "cmp", "core"))
py4dgeo.set_num_threads(int(p.get("threads", 2)))
times = []
for _ in range(int(p.get("repeat", 1))):  # the median of the runs (each with its own epochs and trees)
    t0 = time.perf_counter()
    e1, e2 = py4dgeo.Epoch(ref), py4dgeo.Epoch(cmp_)
    m = py4dgeo.M3C2(
        epochs=(e1, e2),
        corepoints=core,
        cyl_radius=p["projection_scale"] / 2,
        normal_radii=[s / 2 for s in p["normal_scales"]],
        max_distance=p["max_depth"],
        registration_error=p["registration_error"],
        orientation_vector=np.array(p.get("orientation_vector", [0.0, 0.0, 1.0])),
    )
    dist, unc = m.run()
    times.append(time.perf_counter() - t0)
seconds = float(np.median(times))
np.savez(
    d / "py4dgeo.npz",
    distance=dist,
    lod=unc["lodetection"],
    s1=unc["spread1"],
    s2=unc["spread2"],
    n1=unc["num_samples1"],
    n2=unc["num_samples2"],
    normals=m.directions(),
)
(d / "py4dgeo.json").write_text(json.dumps({"seconds": seconds, "version": py4dgeo.__version__}))
