"""``python -m registration._native``: build the C kernels (scripts/setup.sh runs it)."""

import subprocess
import sys

from . import build

try:
    print("built:", ", ".join(build()))
except (OSError, subprocess.CalledProcessError) as e:  # no compiler: the numpy paths serve
    print(f"not built ({e}): the numpy paths serve", file=sys.stderr)
