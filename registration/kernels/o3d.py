"""Single place that imports Open3D: quiet (its C++ side prints on stdout) and lazily loaded."""

from __future__ import annotations

import functools
import sys
import types

import numpy as np


def _without_plotly_viewer() -> None:
    """Open3D's ``visualization`` package imports its plotly viewer, which imports dash and plotly:
    a large part of every command's start. ScanQC never uses
    that viewer, so its module is stood in for before Open3D loads; calling it says why."""
    name = "open3d.visualization.draw_plotly"
    if name in sys.modules:
        return

    def unavailable(*_a, **_k):
        raise RuntimeError(
            "Open3D's plotly viewer is not loaded in ScanQC (import open3d before registration to use it)"
        )

    stub = types.ModuleType(name)
    stub.get_plotly_fig = stub.draw_plotly = stub.draw_plotly_server = unavailable
    sys.modules[name] = stub


@functools.cache
def o3d():
    if "open3d" not in sys.modules:
        _without_plotly_viewer()
    import open3d

    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d


def cloud(points, normals=None, colors=None):
    """An Open3D PointCloud from (N, 3) float64 arrays."""
    m = o3d()
    pc = m.geometry.PointCloud(m.utility.Vector3dVector(points))
    if normals is not None:
        pc.normals = m.utility.Vector3dVector(normals)
    if colors is not None:
        pc.colors = m.utility.Vector3dVector(np.ascontiguousarray(colors, dtype=np.float64))
    return pc
