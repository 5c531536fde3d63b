"""Files a stitch writes (the CLI and the API call this): poses.json, merged.ply,
fused.ply and summary.json in one folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def write_stitch(result, out: Path, *, inputs: list[str], config) -> dict:
    """Write the outputs of ``result`` (a scanqc.registration.StitchResult) into ``out``; returns the
    summary dict (what ``--json`` prints), whose ``files`` lists what was written (all or nothing)."""
    from scanqc.app.outputs import staged

    out = Path(out)
    with staged(out) as tmp:
        return _write(result, out, tmp, inputs=inputs, config=config)


def _write(result, out: Path, tmp: Path, *, inputs, config) -> dict:
    from scanqc.registration import PointCloud, __version__, save_mesh, save_points
    from scanqc.registration.result import jsonable

    files: dict[str, str] = {}
    poses = {
        "world": result.world,
        "convention": "T_world_scan: p_world = R p_scan + t, world = the first placed scan's frame, file units",
        "poses": {k: np.asarray(T).tolist() for k, T in result.poses.items()},
        "unplaced": {s.name: s.reason for s in result.scans if s.status != "placed"},
    }
    (tmp / "poses.json").write_text(json.dumps(jsonable(poses), indent=1) + "\n")
    files["poses"] = str(out / "poses.json")
    if result.merged_points is not None and len(result.merged_points):
        save_points(tmp / "merged.ply", PointCloud(result.merged_points, None, result.merged_normals, "merged"))
        files["merged"] = str(out / "merged.ply")
    if result.mesh is not None:
        save_mesh(tmp / "fused.ply", result.mesh)
        files["mesh"] = str(out / "fused.ply")
    summary = result.to_dict()
    summary.update(
        {
            "mesh": files.get("mesh"),
            "mesh_info": summary.get("mesh"),
            "files": files,
            "inputs": list(inputs),
            "config": jsonable(config.to_dict()),
            "version": __version__,
        }
    )
    files["summary"] = str(out / "summary.json")
    (tmp / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    return summary
