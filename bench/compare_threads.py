"""How our M3C2 and py4dgeo's scale from one thread to two on the bunny (bench/compare.py's case): both sides on
1 and 2 threads, alternated, ``--rounds`` rounds of ``--runs`` runs each, the medians and their ratios.

    .venv/bin/python bench/compare_threads.py [--rounds 3] [--runs 9]

Why: the bunny's ratio against py4dgeo moves with the host's load; this separates what each side gains from the
second core from what one thread costs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.compare import case, ours_m3c2, py4dgeo_m3c2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=9)
    args = ap.parse_args()
    from scanqc.registration.kernels.jit import nb

    A, B, p = case("bunny")
    core = A[::4]
    ours_m3c2(A[:5000], B[:5000], A[:100], p)  # the kernels loaded, not timed
    times: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        for threads in (1, 2):
            nb.set_num_threads(threads)
            times.setdefault(f"ours_{threads}", []).append(ours_m3c2(A, B, core, p, args.runs)[1])
            times.setdefault(f"py4dgeo_{threads}", []).append(py4dgeo_m3c2(A, B, core, p, threads, args.runs)[1])
    med = {k: float(np.median(v)) for k, v in times.items()}
    row = {k: round(1e3 * v, 1) for k, v in med.items()} | {
        "ratio_1_thread": med["ours_1"] / med["py4dgeo_1"],
        "ratio_2_threads": med["ours_2"] / med["py4dgeo_2"],
        "speedup_ours": med["ours_1"] / med["ours_2"],
        "speedup_py4dgeo": med["py4dgeo_1"] / med["py4dgeo_2"],
    }
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}))


if __name__ == "__main__":
    main()
