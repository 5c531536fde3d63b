"""Render the stitched bunny for the README: the ten moved scans as they were given, the merged
cloud coloured by scan, and the TSDF mesh (matplotlib, no GPU).

    python bench/stitch_figure.py [--out docs/stitch-bunny.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.stitch import make_trial
from scanqc.registration.config import StitchConfig
from scanqc.registration.multiview import stitch
from scanqc.registration.transforms import apply


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/stitch-bunny.png")
    a = ap.parse_args()
    clouds, _, _, _, _, T_conf_world = make_trial("bunny", 1000)
    r = stitch(clouds, config=StitchConfig(fusion="tsdf"))
    fig = plt.figure(figsize=(15, 5.2), dpi=110)
    cmap = plt.get_cmap("tab10")
    # the view: the bunny's conf frame (y up), seen from the front
    to_view = lambda P: P[:, [0, 2, 1]] * [1, -1, 1]  # noqa: E731

    ax = fig.add_subplot(1, 3, 1, projection="3d")
    for k, c in enumerate(clouds):
        P = c.points[::15]
        ax.scatter(*to_view(P).T, s=0.3, color=cmap(k % 10))
    ax.set_title(f"input: {len(clouds)} scans, random poses, shuffled")
    ax = fig.add_subplot(1, 3, 2, projection="3d")
    for k, c in enumerate(clouds):
        P = apply(T_conf_world @ r.poses[c.name], c.points[::15])
        ax.scatter(*to_view(P).T, s=0.3, color=cmap(k % 10))
    ax.set_title("stitched (colour = scan)")
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    from scanqc.registration.kernels.o3d import o3d

    m3 = o3d()
    mesh = m3.geometry.TriangleMesh(
        m3.utility.Vector3dVector(apply(T_conf_world, r.mesh.vertices)),
        m3.utility.Vector3iVector(r.mesh.faces.astype(np.int32)),
    )
    mesh = mesh.simplify_quadric_decimation(25000)
    V, F = to_view(np.asarray(mesh.vertices)), np.asarray(mesh.triangles)
    ls = LightSource(azdeg=315, altdeg=45)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = ls.shade_normals(n, fraction=1.0)
    ax.plot_trisurf(V[:, 0], V[:, 1], V[:, 2], triangles=F, color="0.8", linewidth=0, antialiased=False, shade=False)
    ax.collections[-1].set_facecolor(plt.cm.gray(0.25 + 0.7 * shade))
    ax.set_title(f"TSDF mesh: {len(r.mesh.faces):,} triangles")
    for ax in fig.axes:
        ax.view_init(elev=12, azim=-90)
        ax.set_box_aspect((1, 1, 1))
        ax.set_axis_off()
        lo, hi = np.array([-0.1, -0.08, 0.03]), np.array([0.07, 0.09, 0.2])
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
    fig.axes[0].autoscale()
    fig.tight_layout()
    fig.savefig(a.out)
    print(a.out)


if __name__ == "__main__":
    main()
