"""Where a batch's inspections run: here, one after the other (``local``), or as one Ray task per
scan on a cluster (``ray``: a local one started for the run when no address is given, an existing
one with ``auto`` or ``ray://host:port``). Every part runs the same function (:func:`part_outcome`),
so the results do not depend on the engine; a task whose worker dies is retried by Ray, and a part
that still cannot be run is reported with the reason: a batch reports every scan, once."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

ENGINES = ("local", "ray")
RAY_RETRIES = 3


@dataclass(frozen=True)
class PartJob:
    index: int
    scan: str
    cad: str
    request: dict  # InspectRequest.model_dump()
    out: str | None  # this part's report folder
    with_characteristics: bool  # a plan's batch: the characteristics come back too


_MESHES: dict = {}  # one CAD mesh per process (a batch's parts share it)


def part_outcome(job: PartJob) -> dict:
    """Inspect one part (in whatever process runs it): its batch row, and with a plan its characteristics."""
    from scanqc.app.production.characteristics import characteristics
    from scanqc.app.requests import InspectRequest
    from scanqc.app.tasks import inspect_files
    from scanqc.registration import InputError, load_mesh

    row = {"index": job.index, "scan": job.scan}
    try:
        mesh = _MESHES.get(job.cad) or _MESHES.setdefault(job.cad, load_mesh(job.cad))
        r, summ = inspect_files(
            InspectRequest(**job.request),
            Path(job.scan),
            Path(job.cad),
            out=None if job.out is None else Path(job.out),
            cad_mesh=mesh,
        )
    except InputError as exc:
        return {**row, "status": "bad_input", "verdict": None, "reason": str(exc), "stats": None, "files": None}
    row.update(
        status=r.status,
        verdict=r.verdict,
        reason=r.reason,
        stats=summ.get("stats"),
        files=summ.get("files"),
        within_tolerance_pct=None if r.stats is None else r.stats.within_tolerance_pct,
    )
    if job.with_characteristics:
        row["characteristics"] = [asdict(c) for c in characteristics(r, summ, mesh.vertices)]
    return row


def run_local(jobs: list[PartJob], say) -> tuple[list[dict], dict]:
    rows = []
    for k, job in enumerate(jobs):
        say("batch", k / max(len(jobs), 1), f"[{k + 1}/{len(jobs)}] {Path(job.scan).name}")
        rows.append(part_outcome(job))
    return rows, {"engine": "local", "workers": 1}


def start_ray(address: str | None = None) -> bool:
    """Join the cluster at ``address`` (auto, ray://host:port) or start a local one of two CPUs with a small
    object store; single-threaded numerics in its workers (one task a CPU). True when this call started
    Ray (the caller then shuts it down)."""
    import ray

    if ray.is_initialized():
        return False
    env = {"env_vars": {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}}
    kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False, runtime_env=env)
    if address:
        ray.init(address=address, **kw)
    else:
        ray.init(num_cpus=2, object_store_memory=100 * 2**20, **kw)
    return True


def run_ray(jobs: list[PartJob], say, *, address: str | None = None) -> tuple[list[dict], dict]:
    """One task per part; progress as tasks finish; a part whose task fails after its retries is a row
    with status "failed" and the reason (never dropped)."""
    import ray

    started = start_ray(address)
    try:
        task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES, retry_exceptions=False)(part_outcome)
        refs = {task.remote(job): job for job in jobs}
        workers = int(ray.cluster_resources().get("CPU", 0))
        rows, pending, t0 = {}, list(refs), time.perf_counter()
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            job = refs[done[0]]
            try:
                rows[job.index] = ray.get(done[0])
            except Exception as exc:  # the task failed after its retries (a node lost for good): said, not lost
                rows[job.index] = {
                    "index": job.index,
                    "scan": job.scan,
                    "status": "failed",
                    "verdict": None,
                    "stats": None,
                    "files": None,
                    "reason": f"the inspection task failed on the cluster: {type(exc).__name__}",
                }
            say(
                "batch",
                len(rows) / len(jobs),
                f"{len(rows)}/{len(jobs)} parts done on {workers} workers ({time.perf_counter() - t0:.0f} s)",
            )
        return [rows[j.index] for j in jobs], {
            "engine": "ray",
            "workers": workers,
            "address": address or "local (started)",
        }
    finally:
        if started:
            ray.shutdown()
