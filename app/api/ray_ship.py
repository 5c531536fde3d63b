"""An API job on a Ray node that does not share the server's disk (``scanqc api --engine ray --ray-ship``):
its uploads travel through Ray's object store, it runs in a scratch folder with a scratch job store
on that node, and its outcome (the job's row and its output files) comes back the same way for the
server to keep. Progress then shows when the job ends, not while it runs."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

ROW = ("status", "progress", "stage", "error", "result", "verdict")


def pack(paths: list[str]) -> dict[str, bytes]:
    """The job's input files by name (what goes into the object store)."""
    return {Path(p).name: Path(p).read_bytes() for p in paths}


def run_shipped(fn, job_id: str, params: dict, blobs: dict[str, bytes]) -> dict:
    """Run ``fn`` on this node from the shipped inputs; returns the job's row and its output files."""
    from scanqc.app.api.db import SCHEMA, connect

    if params.get("plan"):
        raise ValueError(
            "a plan's inspection keeps its results in the server's data folder: with --ray-ship the cluster "
            "does not see it (share the data folder and leave --ray-ship out)"
        )
    scratch = Path(tempfile.mkdtemp(prefix="scanqc-ray-job-"))
    try:
        folder, db = scratch / "job", scratch / "jobs.sqlite"
        folder.mkdir()
        paths = []
        for name, data in blobs.items():
            (folder / name).write_bytes(data)
            paths.append(str(folder / name))
        with connect(db) as con:
            con.execute(SCHEMA)
            now = time.time()
            con.execute(
                "INSERT INTO jobs (id, kind, status, progress, stage, params, created, updated) VALUES "
                "(?,?,?,?,?,?,?,?)",
                (job_id, "shipped", "running", 0.0, "running", "{}", now, now),
            )
        fn(str(db), job_id, str(folder), paths, params)
        with connect(db) as con:
            row = dict(zip(ROW, con.execute(f"SELECT {', '.join(ROW)} FROM jobs WHERE id=?", (job_id,)).fetchone()))
        out = folder / "out"
        files = (
            {str(f.relative_to(folder)): f.read_bytes() for f in out.rglob("*") if f.is_file()} if out.is_dir() else {}
        )
        return {"row": row, "files": files}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def keep(db: str, job_id: str, folder: str, outcome: dict) -> None:
    """The server's side: the shipped job's files into its folder, its row into the store."""
    from scanqc.app.api.db import update

    base = Path(folder).resolve()
    for rel, data in outcome["files"].items():
        dest = (base / rel).resolve()
        if not dest.is_relative_to(base):  # a path from elsewhere never chooses where a file goes
            continue
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(data)
    update(db, job_id, **{k: v for k, v in outcome["row"].items() if v is not None or k in ("error",)})
