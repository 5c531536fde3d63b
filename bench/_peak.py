"""A process's own peak resident memory: VmHWM of /proc/self/status. Not getrusage's ru_maxrss, which Linux
carries over an exec from the forked copy of the parent: a child started by a 4 GB parent reads 4 GB."""

from __future__ import annotations


def own_peak_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024
