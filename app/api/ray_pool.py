"""The API's jobs on a Ray cluster (``scanqc api --engine ray``): the job store's executor, with the
interface the job store uses of a process pool (``submit`` giving a concurrent future, ``shutdown``).
Each job is one Ray task running the same worker function as the local pool; a task whose worker
dies is retried by Ray. The workers write the job's progress and result into the server's data
folder, so on a cluster of several machines that folder must be on storage they all see."""

from __future__ import annotations

RETRIES = 3


class RayPool:
    _broken = False  # the job store's check of a process pool; Ray replaces its own workers

    def __init__(self, address: str | None = None, *, ship: bool = False) -> None:
        self.ship = ship  # inputs and outcomes through the object store (nodes without the server's disk)
        from scanqc.app.production.engines import start_ray

        self._started = start_ray(address)
        self._tasks: dict = {}
        self.address = address or "local (started)"

    @property
    def workers(self) -> int:
        import ray

        return int(ray.cluster_resources().get("CPU", 0))

    def submit(self, fn, *args):
        import ray

        if self.ship:
            return self._submit_shipped(fn, *args)
        task = self._tasks.get(fn)
        if task is None:
            task = self._tasks[fn] = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(fn)
        return task.remote(*args).future()

    def _submit_shipped(self, fn, db: str, job_id: str, folder: str, paths: list[str], params: dict):
        """The job on any node: its uploads in the object store, its outcome kept here before the future ends."""
        from concurrent.futures import Future

        import ray

        from scanqc.app.api.ray_ship import keep, pack, run_shipped

        task = self._tasks.get("shipped")
        if task is None:
            task = self._tasks["shipped"] = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(
                run_shipped
            )
        inner = task.remote(fn, job_id, params, ray.put(pack(paths))).future()
        outer: Future = Future()

        def done(f) -> None:
            try:
                keep(db, job_id, folder, f.result())
                outer.set_result(None)
            except BaseException as exc:  # the job store's callback reports it (the job ends failed)
                outer.set_exception(exc)

        inner.add_done_callback(done)
        return outer

    def shutdown(self, wait: bool = False, cancel_futures: bool = False) -> None:
        import ray

        if self._started and ray.is_initialized():
            ray.shutdown()
