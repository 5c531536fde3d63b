"""ScanQC registration library: arrays and files in, frozen results with diagnostics out.

It never prints, never exits and never imports the front ends (app/, viser, fastapi, typer).
Heavy dependencies (Open3D, small_gicp, trimesh) load on first use.
"""

import logging as _logging

_logging.getLogger(__name__).addHandler(_logging.NullHandler())

from .config import AlignConfig, Convergence, IcpLevel  # noqa: E402
from .errors import InputError, ParameterError, ScanQCError  # noqa: E402
from .geometry import Mesh, PointCloud  # noqa: E402
from .io import load, load_mesh, load_points, save_mesh, save_points  # noqa: E402
from .pipeline import PreparedCloud, align, align_prepared, prepare  # noqa: E402
from .result import RegistrationResult  # noqa: E402
from .config import StitchConfig  # noqa: E402
from .multiview import StitchResult, stitch, stitch_files  # noqa: E402
from .transforms import apply, invert, pose_error  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "AlignConfig", "Convergence", "IcpLevel", "InputError", "ParameterError", "ScanQCError", "Mesh", "PointCloud",
    "load", "load_mesh", "load_points", "save_mesh", "save_points", "PreparedCloud", "align", "align_prepared", "prepare",
    "RegistrationResult", "StitchConfig", "StitchResult", "stitch", "stitch_files", "apply", "invert", "pose_error", "__version__",
]
