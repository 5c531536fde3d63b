"""Jobs for the REST API: the jobs database (:mod:`.db`) plus a data folder, and a bounded pool of worker
processes (their bodies: :mod:`.workers`). Workers write their own progress into the store (WAL mode), so the server
process only
reads; a job left queued or running by a server that died is marked failed on the next start."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import threading
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from scanqc.app.api.db import SCHEMA, connect, public, update


class QueueFull(Exception):
    pass


class JobStore:
    def __init__(
        self,
        data_dir: Path,
        *,
        workers: int | None = None,
        max_pending: int | None = None,
        engine: str = "local",
        ray_address: str | None = None,
        ray_ship: bool = False,
    ) -> None:
        if engine not in ("local", "ray"):
            raise ValueError(f"--engine must be local or ray, got {engine!r}")
        self.engine, self.ray_address, self.ray_ship = engine, ray_address, ray_ship
        self.dir = Path(data_dir)
        (self.dir / "jobs").mkdir(parents=True, exist_ok=True)
        self.db = self.dir / "scanqc.sqlite"
        with connect(self.db) as con:
            con.execute(SCHEMA)
            now = time.time()
            con.execute(
                "UPDATE jobs SET status='failed', error=?, updated=? WHERE status IN ('queued', 'running')",
                ("the server stopped while this job was queued or running; submit it again", now),
            )
        self.workers = workers or os.cpu_count() or 1
        self.max_pending = max_pending or 4 * self.workers
        self._lock = threading.Lock()
        self._pool_lock = threading.Lock()
        self._submitted: dict[str, tuple] = {}  # job id -> (fn, paths, params) until it ends
        self.replacements = 0
        self.last_loss: str | None = None
        self.pool = self._new_pool()
        if engine == "ray":
            self.workers = self.pool.workers
            self.max_pending = max_pending or 4 * max(self.workers, 1)

    def _new_pool(self):
        import multiprocessing

        if self.engine == "ray":
            from scanqc.app.api.ray_pool import RayPool

            return RayPool(self.ray_address, ship=self.ray_ship)

        from scanqc.app.api.workers import watch_parent

        # spawn, not fork: the server process holds threads (uvicorn, viser) and Open3D state
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=watch_parent,
            initargs=(os.getpid(),),
        )

    def pool_state(self) -> dict:
        """What health reports of the workers: their number, how often the pool was replaced and why."""
        broken = bool(getattr(self.pool, "_broken", False))
        return {
            "workers": self.workers,
            "state": "broken" if broken else "ok",
            "replaced": self.replacements,
            "last_loss": self.last_loss,
            "engine": self.engine,
        }

    def job_dir(self, job_id: str) -> Path:
        return self.dir / "jobs" / job_id

    def pending(self) -> int:
        with connect(self.db) as con:
            return con.execute("SELECT COUNT(*) FROM jobs WHERE status IN ('queued', 'running')").fetchone()[0]

    def create(self, kind: str, params: dict, *, status: str = "queued") -> str:
        with self._lock:
            if status == "queued" and self.pending() >= self.max_pending:
                raise QueueFull(f"{self.max_pending} jobs are already queued or running; try again later")
            job_id = uuid.uuid4().hex
            now = time.time()
            with connect(self.db) as con:
                con.execute(
                    "INSERT INTO jobs (id, kind, status, progress, stage, params, created, updated) VALUES "
                    "(?,?,?,?,?,?,?,?)",
                    (job_id, kind, status, 0.0, status, json.dumps(params), now, now),
                )
            self.job_dir(job_id).mkdir(parents=True, exist_ok=True)
            return job_id

    def submit(self, job_id: str, fn, paths: list[str], params: dict) -> None:
        """Run ``fn(db, job_id, folder, paths, params)`` in a worker process (a broken pool is replaced first)."""
        from concurrent.futures.process import BrokenProcessPool

        self._submitted[job_id] = (fn, paths, params)
        for _ in range(2):
            pool = self.pool
            try:
                fut = pool.submit(fn, str(self.db), job_id, str(self.job_dir(job_id)), paths, params)
                break
            except (BrokenProcessPool, RuntimeError):
                self._replace(pool, "the pool was broken when a job arrived")
        else:
            self._submitted.pop(job_id, None)
            update(str(self.db), job_id, status="failed", error="no worker process could be started")
            return
        fut.add_done_callback(lambda f: self._finished(job_id, f))

    def _replace(self, broken, why: str) -> None:
        with self._pool_lock:
            if self.pool is broken:  # the first to notice replaces it; the others find the new one
                self.pool = self._new_pool()
                self.replacements += 1
                self.last_loss = why
                broken.shutdown(wait=False, cancel_futures=True)

    def _finished(self, job_id: str, fut) -> None:
        """A job whose worker died: failed when it had started (the kill was probably about it), run
        again on a new pool when it was still waiting. A job never stays queued or running."""
        from concurrent.futures.process import BrokenProcessPool

        args = self._submitted.pop(job_id, None)
        if fut.cancelled():  # the server is stopping; a restart marks it failed
            return
        exc = fut.exception()
        if exc is None:
            return
        if not isinstance(exc, BrokenProcessPool):
            update(
                str(self.db),
                job_id,
                status="failed",
                stage="failed",
                error=f"worker process ended: {type(exc).__name__}: {exc}",
            )
            return
        pool = self.pool
        how = how_it_stopped(pool)
        if getattr(pool, "_broken", False):
            self._replace(pool, f"a worker process stopped ({how})")
        job = self.get(job_id)
        if job is not None and job["status"] == "queued" and args is not None:
            self.submit(job_id, *args)
            return
        update(
            str(self.db),
            job_id,
            status="failed",
            stage="failed",
            error=f"the worker stopped ({how}) while running this job; submit it again",
        )

    def get(self, job_id: str, kind: str | None = None, *, with_params: bool = False) -> dict | None:
        with connect(self.db) as con:
            con.row_factory = sqlite3.Row
            row = con.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row is None or (kind is not None and row["kind"] != kind):
            return None
        out = public(row)
        if with_params:
            out["params"] = json.loads(row["params"] or "{}")
        return out

    def set_params(self, job_id: str, params: dict, *, status: str | None = None) -> None:
        fields = {"params": json.dumps(params)}
        if status:
            fields["status"] = status
        update(str(self.db), job_id, **fields)

    def list(self, kind: str, *, limit: int, offset: int) -> tuple[list[dict], int]:
        with connect(self.db) as con:
            con.row_factory = sqlite3.Row
            rows = con.execute(
                "SELECT * FROM jobs WHERE kind=? ORDER BY created DESC LIMIT ? OFFSET ?", (kind, limit, offset)
            ).fetchall()
            total = con.execute("SELECT COUNT(*) FROM jobs WHERE kind=?", (kind,)).fetchone()[0]
        return [public(r, brief=True) for r in rows], total

    def delete(self, job_id: str, kind: str) -> bool:
        job = self.get(job_id, kind)
        if job is None:
            return False
        with connect(self.db) as con:
            con.execute("DELETE FROM jobs WHERE id=?", (job_id,))
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
        return True

    def close(self) -> None:
        self._submitted.clear()
        self.pool.shutdown(wait=False, cancel_futures=True)


_CRASHES = {"SIGSEGV", "SIGBUS", "SIGABRT", "SIGFPE", "SIGILL"}


def how_it_stopped(pool) -> str:
    """How a broken pool's worker ended, from its exit status: the signal that killed it (SIGKILL: the
    out-of-memory killer or a kill; SIGSEGV and the like: a crash in native code), or its exit code."""
    import signal

    procs = list((getattr(pool, "_processes", None) or {}).values())
    deadline = time.monotonic() + 1.0  # a worker's pipe closes a moment before its exit status can be read
    while not (codes := [p.exitcode for p in procs if p.exitcode not in (None, 0)]) and time.monotonic() < deadline:
        time.sleep(0.02)
    code = next((c for c in codes if c != -signal.SIGTERM), codes[0] if codes else None)
    if code is None:
        return "killed, e.g. out of memory"
    if code > 0:
        return f"it exited with code {code}"
    try:
        name = signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"
    if name == "SIGKILL":
        return "killed by SIGKILL: the out-of-memory killer, or a kill"
    if name in _CRASHES:
        return f"it crashed: {name}, a fault in native code"
    return f"ended by {name}"
