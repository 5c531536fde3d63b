"""Fuzz the readers in a process of its own, with its memory capped (``resource.setrlimit``) and a
time limit per file: random bytes and mutated real files (bytes flipped, truncated, header numbers
changed) under every extension. Every outcome must be a geometry or an InputError; anything else,
or a file that takes too long, is printed and the exit code is 1.

    python -m tests.fuzz_readers --examples 150 --seed 0
"""

from __future__ import annotations

import argparse
import re
import resource
import signal
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SEEDS = [ROOT / "samples" / "bunny" / "bun000.ply", ROOT / "samples" / "cad" / "featuretype.STL"]
EXTS = (".ply", ".pcd", ".xyz", ".csv", ".pts", ".npy", ".stl", ".obj", ".off")


class TooSlow(Exception):
    pass


def _mutate(rng: np.random.Generator, data: bytes) -> bytes:
    b = bytearray(data)
    kind = rng.integers(0, 5)
    if kind == 0 and b:  # flip bytes
        for i in rng.integers(0, len(b), size=max(1, len(b) // 2000)):
            b[i] = int(rng.integers(0, 256))
    elif kind == 1:  # truncate
        b = b[: int(rng.integers(0, max(1, len(b))))]
    elif kind == 2:  # change a number in the header
        head = bytes(b[:400])
        m = list(re.finditer(rb"\d+", head))
        if m:
            g = m[int(rng.integers(0, len(m)))]
            b[g.start() : g.end()] = str(int(rng.choice([0, 1, 7, 10**6, 10**12, 2**31 - 1]))).encode()
    elif kind == 3:  # random bytes
        b = bytearray(rng.integers(0, 256, int(rng.integers(1, 5000)), dtype=np.uint8).tobytes())
    else:  # swap the byte order line
        b = bytearray(bytes(b).replace(b"binary_little_endian", b"binary_big_endian", 1))
    return bytes(b)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--examples", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--memory-gb", type=float, default=3.0)
    ap.add_argument("--seconds", type=int, default=20)
    args = ap.parse_args()
    cap = int(args.memory_gb * (1 << 30))
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    from scanqc.registration import InputError, load

    def alarm(*_):
        raise TooSlow()

    signal.signal(signal.SIGALRM, alarm)
    rng = np.random.default_rng(args.seed)
    seeds = [p.read_bytes() for p in SEEDS]
    bad = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.examples):
            path = Path(d) / f"f{k}{EXTS[k % len(EXTS)]}"
            path.write_bytes(_mutate(rng, seeds[k % len(seeds)]))
            signal.alarm(args.seconds)
            try:
                load(path)
            except InputError as exc:
                if "\n" in str(exc):
                    bad.append(f"{path.name}: multi-line message {str(exc)!r}")
            except TooSlow:
                bad.append(f"{path.name}: over {args.seconds} s")
            except BaseException as exc:
                bad.append(f"{path.name}: {type(exc).__name__}: {str(exc)[:200]}")
            finally:
                signal.alarm(0)
    for line in bad:
        print(line)
    print(f"{args.examples} files, {len(bad)} not refused cleanly")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
