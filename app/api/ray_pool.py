"""The API's jobs on a Ray cluster (``scanqc api --engine ray``): the job store's executor, with the
interface the job store uses of a process pool (``submit`` giving a concurrent future, ``shutdown``).
Each job is one Ray task running the same worker function as the local pool; a task whose worker
dies is retried by Ray. The workers write the job's progress and result into the server's data
folder, so on a cluster of several machines that folder must be on storage they all see."""

from __future__ import annotations

RETRIES = 3


class RayPool:
    _broken = False  # the job store's check of a process pool; Ray replaces its own workers

    def __init__(self, address: str | None = None) -> None:
        import ray

        self._started = not ray.is_initialized()
        if self._started:
            env = {"env_vars": {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}}
            kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False, runtime_env=env)
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=2, object_store_memory=100 * 2**20, **kw)
        self._tasks: dict = {}
        self.address = address or "local (started)"

    @property
    def workers(self) -> int:
        import ray

        return int(ray.cluster_resources().get("CPU", 0))

    def submit(self, fn, *args):
        import ray

        task = self._tasks.get(fn)
        if task is None:
            task = self._tasks[fn] = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=False)(fn)
        return task.remote(*args).future()

    def shutdown(self, wait: bool = False, cancel_futures: bool = False) -> None:
        import ray

        if self._started and ray.is_initialized():
            ray.shutdown()
