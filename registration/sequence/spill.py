"""What a long LiDAR run keeps but rarely reads (keyframes' maps, the output map's frames) on disk, in a
temporary folder removed with its owner: what the run holds in memory then follows the local map, not the
sequence's length."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from scanqc.registration.sequence.frames import voxel_subset


class Spill:
    """Arrays by key in a temporary folder (made on the first one, removed when this object goes)."""

    def __init__(self) -> None:
        self._dir: str | None = None

    def put(self, key: int | str, a: NDArray) -> None:
        if self._dir is None:
            import shutil
            import tempfile
            import weakref

            self._dir = tempfile.mkdtemp(prefix="scanqc-sequence-")
            weakref.finalize(self, shutil.rmtree, self._dir, ignore_errors=True)
        np.save(f"{self._dir}/{key}.npy", a)

    def get(self, key: int | str) -> NDArray:
        return np.load(f"{self._dir}/{key}.npy")


class MapFrames:
    """The output map's frames, each in its own sensor frame (x, y, z, intensity or NaN; float32) on disk until
    the final poses place them; :meth:`build` merges them a batch at a time, one point a voxel (the first
    seen, in frame order), so the whole map is never held point by point."""

    def __init__(self) -> None:
        self.spill, self.intensity = Spill(), True
        self.frames: list[int] = []

    def add(self, k: int, P: NDArray, intensity: NDArray | None) -> None:
        self.intensity &= intensity is not None
        i = np.full(len(P), np.nan) if intensity is None else intensity
        self.spill.put(f"m{k}", np.c_[P, i].astype(np.float32))
        self.frames.append(k)

    def renew(self, k: int, P: NDArray) -> None:
        """Frame k's points again (deskewed once its motion was known), its intensities kept."""
        if k in self.frames:
            old = self.spill.get(f"m{k}")
            self.spill.put(f"m{k}", np.c_[P, old[:, 3]].astype(np.float32))

    def build(self, poses: NDArray, voxel: float, batch: int = 32) -> tuple[NDArray, NDArray | None]:
        if not self.frames:
            return np.zeros((0, 3)), None
        kept = np.zeros((0, 4))
        for s in range(0, len(self.frames), batch):
            parts = [kept]
            for k in self.frames[s : s + batch]:
                F = self.spill.get(f"m{k}").astype(np.float64)
                parts.append(np.c_[F[:, :3] @ poses[k][:3, :3].T + poses[k][:3, 3], F[:, 3]])
            kept = np.vstack(parts)
            kept = kept[voxel_subset(kept[:, :3], voxel)]
        return kept[:, :3], (kept[:, 3].astype(np.float32) if self.intensity else None)
