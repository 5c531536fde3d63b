"""ScanQC registration library: arrays and files in, frozen results with diagnostics out.

It never prints, never exits and never imports the front ends (app/, viser, fastapi, typer).
Heavy dependencies (Open3D, small_gicp, trimesh) load on first use.
"""

import logging as _logging
import os as _os

# Two GNU OpenMP runtimes share the cores (numba's kernels and small_gicp's, which bundles its own): by
# default each spins ~300,000 turns after a parallel region, taking the cores from the other. A short spin
# keeps back-to-back launches cheap without that (odometry 41 -> 64-68 frames/s; docs/benchmarks.md). Set
# before either runtime loads; a value the user set wins.
_os.environ.setdefault("GOMP_SPINCOUNT", "1000")

_logging.getLogger(__name__).addHandler(_logging.NullHandler())

from scanqc.registration.config import AlignConfig, Convergence, IcpLevel, StitchConfig  # noqa: E402
from scanqc.registration.errors import InputError, ParameterError, ScanQCError  # noqa: E402
from scanqc.registration.geometry import Mesh, PointCloud  # noqa: E402

# The rest load on first use (PEP 562): importing the package, or one of its small modules such as
# ``scanqc.registration.config``, does not import the readers, the pipeline and multi-view stitching.
_LAZY = {
    "load": "io",
    "load_mesh": "io",
    "load_points": "io",
    "save_mesh": "io",
    "save_points": "io",
    "PreparedCloud": "pairwise.pipeline",
    "align": "pairwise.pipeline",
    "align_prepared": "pairwise.pipeline",
    "prepare": "pairwise.pipeline",
    "RegistrationResult": "pairwise.result",
    "StitchResult": "multiview",
    "stitch": "multiview",
    "stitch_files": "multiview",
    "InspectConfig": "inspection.config",
    "InspectionResult": "inspection.pipeline",
    "inspect": "inspection.pipeline",
    "rejudge": "inspection.pipeline",
    "Tolerance": "inspection.statistics",
    "CompareConfig": "inspection.comparison",
    "Comparison": "inspection.comparison",
    "compare": "inspection.compare",
    "ShapeFit": "fit.shapes",
    "fit_shape": "fit.shapes",
    "apply": "transforms",
    "invert": "transforms",
    "pose_error": "transforms",
}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'scanqc.registration' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__version__ = "0.1.0"

__all__ = [
    "AlignConfig",
    "Convergence",
    "IcpLevel",
    "InputError",
    "ParameterError",
    "ScanQCError",
    "Mesh",
    "PointCloud",
    "load",
    "load_mesh",
    "load_points",
    "save_mesh",
    "save_points",
    "PreparedCloud",
    "align",
    "align_prepared",
    "prepare",
    "RegistrationResult",
    "StitchConfig",
    "StitchResult",
    "stitch",
    "stitch_files",
    "InspectConfig",
    "InspectionResult",
    "inspect",
    "rejudge",
    "Tolerance",
    "CompareConfig",
    "Comparison",
    "compare",
    "ShapeFit",
    "fit_shape",
    "apply",
    "invert",
    "pose_error",
    "__version__",
]
