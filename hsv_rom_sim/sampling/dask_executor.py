"""Dask executor for sampling (optional extra ``dask``): chunks of points as tasks on a cluster.

``DaskExecutor(address)`` connects to a running scheduler; with no address it starts a
``LocalCluster`` of ``workers`` single-threaded worker processes for the run. The context (the
plant) is scattered to every worker once; chunk tasks stream back in completion order, at most
``2 * workers`` in flight, and the caller writes each into the sample store as it arrives. A
worker that dies mid-task has its task rerun elsewhere by the scheduler; each chunk is yielded
exactly once.
"""
from __future__ import annotations

import os
from typing import Any, Callable, Iterable, Iterator

__all__ = ["DaskExecutor", "local_cluster"]


def local_cluster(workers: int) -> Any:
    """A ``distributed.LocalCluster`` of ``workers`` single-threaded worker processes, quiet and
    without a dashboard; the scheduler's HTTP server (health, metrics) on a free port of
    localhost, not on 8787, which another cluster or a user's own dashboard may hold."""
    from distributed import LocalCluster
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        silence_logs=40, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


class DaskExecutor:
    """Run chunk tasks on a Dask cluster (``address``) or a LocalCluster of ``workers`` processes."""

    def __init__(self, address: str | None = None, workers: int | None = None,
                 client: Any = None, retries: int = 2) -> None:
        try:
            import distributed  # noqa: F401
        except ImportError as exc:  # pragma: no cover - exercised only without the extra
            raise ImportError("executor 'dask' needs dask.distributed (pip install .[dask])") from exc
        if workers is not None and (not isinstance(workers, int) or workers < 0):
            raise ValueError(f"executor.workers: must be an integer >= 0 (0 = all cores), got {workers!r}")
        self.address = address
        self.workers = workers or os.cpu_count() or 1
        self.client = client
        self.retries = int(retries)

    def _client(self):
        from distributed import Client
        if self.client is not None:
            return self.client, None
        if self.address:
            return Client(self.address), None
        cluster = local_cluster(self.workers)
        return Client(cluster), cluster

    def run(self, fn: Callable[..., Any], context: Any,
            tasks: Iterable[tuple[Any, tuple]]) -> Iterator[tuple[Any, Any]]:
        from distributed import as_completed
        client, cluster = self._client()
        try:
            n_workers = max(1, len(client.scheduler_info().get("workers", {})) or self.workers)
            ctx = client.scatter(context, broadcast=True)
            tasks = iter(tasks)
            keys: dict[Any, Any] = {}
            ac = as_completed()

            def submit_next() -> bool:
                try:
                    key, args = next(tasks)
                except StopIteration:
                    return False
                fut = client.submit(fn, ctx, *args, pure=False, retries=self.retries)
                keys[fut.key] = key
                ac.add(fut)
                return True

            for _ in range(2 * n_workers):
                if not submit_next():
                    break
            for fut in ac:
                key = keys.pop(fut.key)
                result = fut.result()
                fut.release()
                yield key, result
                submit_next()
        finally:
            if cluster is not None:
                client.close()
                cluster.close()
