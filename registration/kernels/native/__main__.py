"""``python -m scanqc.registration.kernels.native``: build the C kernels (scripts/setup.sh runs it); without a
compiler it says
so and the numpy paths serve."""

import subprocess
import sys

from scanqc.registration.kernels.native import build

try:
    sys.stdout.write("built: " + ", ".join(build()) + "\n")
except (OSError, subprocess.CalledProcessError) as e:
    sys.stderr.write(f"not built ({e}): the numpy paths serve\n")
