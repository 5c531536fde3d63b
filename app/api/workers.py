"""Worker-process bodies of the API's jobs: each rebuilds the job's request model from the stored
params and runs the same task as the CLI (:mod:`scanqc.app.tasks`), writing progress and the result into
the store. A worker orphaned by a killed server stops at its next report."""

from __future__ import annotations

import json
import os
from pathlib import Path

from scanqc.app.api.db import update

_PARENT: list[int] = []


def watch_parent(parent: int) -> None:
    """Pool initializer: an idle worker whose server died (SIGKILL leaves it orphaned) exits within a
    second instead of living on; a busy one also stops at its next progress report."""
    import threading
    import time

    _PARENT[:] = [parent]

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(3)

    threading.Thread(target=watch, name="scanqc-parent-watch", daemon=True).start()


def _start_worker() -> None:
    """Remember the server process: a worker orphaned by a killed server stops at its next report
    instead of writing into a store that the restarted server has already reconciled."""
    _PARENT[:] = [os.getppid()]


def _orphaned() -> bool:
    return bool(_PARENT) and os.getppid() != _PARENT[0]


def _progress(db: str, job_id: str):
    import time

    last = [0.0]

    def say(stage: str, fraction: float, message: str) -> None:
        if _orphaned():
            os._exit(3)
        now = time.time()
        if now - last[0] > 0.2 or fraction >= 1.0:
            last[0] = now
            update(
                db,
                job_id,
                status="running",
                progress=float(min(max(fraction, 0.0), 0.99)),
                stage=f"{stage}: {message}"[:300],
            )

    return say


def client_words(text: str, folder: str, names: dict[str, str]) -> str:
    """A message in the client's own terms: each stored upload by its field and file name ("scan (part7.ply)"),
    a file inside an unpacked zip by its member path, and nothing of where the server keeps the job."""
    for stored, client in sorted(names.items(), key=lambda kv: -len(kv[0])):
        text = text.replace(stored, client)
    job = Path(folder)
    for prefix, words in ((job / "sequence", ""), (job / "out", ""), (job, ""), (job.parents[1], "")):
        text = text.replace(f"{prefix}/", words).replace(str(prefix), "the job's folder")
    return text


def _run(db: str, job_id: str, work, folder: str = "", names: dict[str, str] | None = None) -> None:
    """Run ``work(say) -> (result, summary, verdict)`` and store its outcome; any error ends the job
    ``failed`` with the reason, in the client's terms (:func:`client_words`: no server path)."""
    from scanqc.app.requests import RequestError
    from scanqc.registration import InputError, ParameterError
    from scanqc.registration.result import jsonable

    def words(text: str) -> str:
        return client_words(text, folder, names or {}) if folder else text

    _start_worker()
    update(db, job_id, status="running", stage="loading")
    try:
        result, summ, verdict = work(_progress(db, job_id))
        summ.pop("files", None)
        if _orphaned():
            os._exit(3)
        update(
            db,
            job_id,
            status="done",
            progress=1.0,
            stage="done",
            result=json.dumps(jsonable(summ), allow_nan=False),
            verdict=verdict,
            error=None if result.ok else words(result.reason),
        )
    except (InputError, ParameterError, RequestError, ValueError, MemoryError) as exc:
        update(db, job_id, status="failed", stage="failed", error=words(str(exc) or type(exc).__name__))
    except Exception as exc:
        update(
            db,
            job_id,
            status="failed",
            stage="failed",
            error=words(f"internal error: {type(exc).__name__}: {exc}")[:1000],
        )


def run_inspection(db: str, job_id: str, folder: str, paths: list[str], params: dict) -> None:
    from scanqc.app.requests import InspectRequest
    from scanqc.app.tasks import inspect_files

    def work(say):
        if params.get("plan"):  # by a plan: its CAD, its options, the results kept with it
            from scanqc.app.production.plan import read_plan
            from scanqc.app.production.run import inspect_part

            pl = params["plan"]
            r, summ, _ = inspect_part(
                read_plan(Path(pl["file"])),
                Path(pl["file"]),
                Path(paths[0]),
                given=pl["given"],
                db=Path(pl["db"]),
                out=Path(folder) / "out",
                on_progress=say,
            )
            summ["scan"], summ["cad"] = params.get("scan_name", "scan"), params.get("cad_name", "cad")
            summ["plan"].pop("db", None)  # a server path
            return r, summ, r.verdict
        req = InspectRequest(**params["request"])
        r, summ = inspect_files(
            req,
            paths[0],
            paths[1],
            out=Path(folder) / "out",
            scan_name=params.get("scan_name", "scan"),
            cad_name=params.get("cad_name", "cad"),
            on_progress=say,
        )
        return r, summ, r.verdict

    names = {paths[0]: f"scan ({params.get('scan_name', 'scan')})"}
    if len(paths) > 1:
        names[paths[1]] = f"cad ({params.get('cad_name', 'cad')})"
    _run(db, job_id, work, folder, names)


def run_alignment(db: str, job_id: str, folder: str, paths: list[str], params: dict) -> None:
    from scanqc.app.requests import AlignRequest
    from scanqc.app.tasks import align_files

    def work(say):
        req = AlignRequest(**params["request"])
        out = Path(folder) / "out"
        out.mkdir(parents=True, exist_ok=True)
        r, summ = align_files(
            req, paths[0], paths[1], save_aligned=out / "aligned.ply" if req.save_aligned else None, on_progress=say
        )
        summ.pop("aligned", None)  # a server path: the file is served at .../aligned.ply
        summ["source"], summ["target"] = "source", "target"
        return r, summ, None

    names = {paths[0]: f"source ({params.get('source_name', 'source')})"}
    names[paths[1]] = f"target ({params.get('target_name', 'target')})"
    _run(db, job_id, work, folder, names)


def run_comparison(db: str, job_id: str, folder: str, paths: list[str], params: dict) -> None:
    from scanqc.app.compare_out import compare_files
    from scanqc.app.requests import CompareRequest

    def work(say):
        req = CompareRequest(**params["request"])
        out = Path(folder) / "out"
        out.mkdir(parents=True, exist_ok=True)
        core = paths[2] if len(paths) > 2 else None
        r, summ = compare_files(
            req,
            paths[0],
            paths[1],
            out=out,
            core_points=core,
            reference_name=params.get("reference_name"),
            compared_name=params.get("compared_name"),
            on_progress=say,
        )
        return r, summ, None

    names = {paths[0]: f"reference ({params.get('reference_name', 'reference')})"}
    names[paths[1]] = f"compared ({params.get('compared_name', 'compared')})"
    _run(db, job_id, work, folder, names)


def run_stitch(db: str, job_id: str, folder: str, paths: list[str], params: dict) -> None:
    from scanqc.app.requests import StitchRequest
    from scanqc.app.tasks import stitch_paths

    def work(say):
        req = StitchRequest(**params["request"])
        # scans are reported by their uploaded names (stored as scanNNN.<ext>)
        r, summ = stitch_paths(req, paths, Path(folder) / "out", names=params["names"], on_progress=say)
        summ.pop("mesh", None)
        return r, summ, None

    _run(db, job_id, work, folder, {p: f"scan {k + 1} ({n})" for k, (p, n) in enumerate(zip(paths, params["names"]))})


def run_rgbd(db: str, job_id: str, folder: str, paths: list[str], params: dict) -> None:
    from scanqc.app.archive import extract_zip
    from scanqc.app.requests import RgbdRequest
    from scanqc.app.tasks import rgbd_folder

    def work(say):
        req = RgbdRequest(**params["request"])
        seq = extract_zip(Path(paths[0]), Path(folder) / "sequence", max_bytes=int(params["max_bytes"]))
        r, summ = rgbd_folder(req, seq, Path(folder) / "out", on_progress=say)
        return r, summ, None

    _run(db, job_id, work, folder, {paths[0]: f"sequence ({params.get('sequence_name', 'sequence.zip')})"})


def run_odometry(db: str, job_id: str, folder: str, paths: list[str], params: dict) -> None:
    from scanqc.app.archive import extract_zip
    from scanqc.app.odometry_out import odometry_folder
    from scanqc.app.requests import OdometryRequest

    class _Outcome:
        def __init__(self, summ: dict) -> None:
            self.ok, self.reason = summ["status"] == "ok", summ["reason"]

    def work(say):
        req = OdometryRequest(**params["request"])
        seq = extract_zip(Path(paths[0]), Path(folder) / "frames", max_bytes=int(params["max_bytes"]), kind="frames")
        _, summ = odometry_folder(seq, Path(folder) / "out", config=req.to_config(), on_progress=say)
        summ.pop("input", None)  # a server path
        return _Outcome(summ), summ, None

    _run(db, job_id, work, folder, {paths[0]: f"frames ({params.get('frames_name', 'frames.zip')})"})
