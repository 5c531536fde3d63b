"""One resolution of a cloud in the local frame: its points, KD-tree, normals and colour gradients."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.cloud.colors import color_gradients, intensity
from scanqc.registration.cloud.neighbors import Tree
from scanqc.registration.cloud.normals import estimate_normals


class CloudLevel:
    """One resolution of a cloud in the local frame: points, a KD-tree, and oriented normals
    (estimated on first use, with radius ``normal_radius``)."""

    def __init__(
        self,
        voxel: float,
        points: NDArray,
        normal_radius: float | None,
        normals: NDArray | None = None,
        colors: NDArray | None = None,
    ) -> None:
        self.voxel = float(voxel)
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.normal_radius = None if normal_radius is None else float(normal_radius)
        self.tree = Tree(self.points)
        self._normals = normals
        self.colors = None if colors is None else np.asarray(colors, dtype=np.float64)  # (N, 3) in [0, 1]
        self._gradients = None

    @property
    def color_gradients(self) -> NDArray[np.float64]:
        """Intensity gradients in the tangent planes (colored ICP's target side), on first use."""
        if self._gradients is None:
            self._gradients = color_gradients(self.points, self.normals, intensity(self.colors), self.tree)
        return self._gradients

    @property
    def normals(self) -> NDArray[np.float64]:
        if self._normals is None:
            self._normals = estimate_normals(
                self.points, self.normal_radius, max_nn=30 if self.normal_radius else 20, tree=self.tree
            )
        return self._normals

    def __len__(self) -> int:
        return len(self.points)
