"""Where a job's shard tasks run: in this process, in local worker processes, or on a Dask
cluster. Each finished shard is handed to ``record`` as it comes (the job updates its partial
manifest there, so a killed run resumes); workers use one BLAS and OpenCV thread each."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from threadpoolctl import threadpool_limits

from ..errors import LaserlineError

__all__ = ["EXECUTORS", "run_tasks"]

EXECUTORS = ("process", "dask")


def one_thread_per_worker() -> None:
    """Worker processes already use every core between them: one BLAS and OpenCV thread each.

    Without this, each worker keeps OpenBLAS's thread pool, whose threads spin against the
    other workers' (measured: 2 workers slower than 1)."""
    import cv2

    cv2.setNumThreads(1)
    threadpool_limits(1)


def _start_worker() -> None:
    """A local worker process: one thread each, and it ends when its parent does (killed, say),
    instead of writing the job's remaining shards on its own."""
    one_thread_per_worker()
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, name="laserline-parent-watch", daemon=True).start()


def run_tasks(
    work: Callable,
    tasks: Sequence,
    todo: Sequence[int],
    record: Callable[[int, object], None],
    executor: str = "process",
    workers: int = 1,
    scheduler: str | None = None,
    key: str = "laserline",
) -> None:
    """``record(k, work(tasks[k]))`` for every k of ``todo``, as each finishes: in this process
    (``workers`` 1), in ``workers`` spawned local processes, or (executor "dask") on the Dask
    cluster at ``scheduler`` (default: a local one of ``workers`` processes; tasks named
    ``<key>-<k>``)."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    with threadpool_limits(1):  # one BLAS thread per process: the workers share the cores
        if executor == "dask":
            _run_on_dask(work, tasks, todo, record, workers, scheduler, key)
        elif workers <= 1:
            for k in todo:
                record(k, work(tasks[k]))
        else:
            # spawn, not fork: a forked child inherits locks held by the parent's threads
            # (open3d's, OpenBLAS's) and can hang; spawned workers start clean.
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_start_worker) as pool:
                futures = {pool.submit(work, tasks[k]): k for k in todo}
                for fut in as_completed(futures):
                    record(futures[fut], fut.result())


def _run_on_dask(
    work: Callable,
    tasks: Sequence,
    todo: Sequence[int],
    record: Callable[[int, object], None],
    workers: int,
    scheduler: str | None,
    key: str,
) -> None:
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_as_completed
    except ImportError as exc:
        raise LaserlineError("--executor dask needs dask.distributed: pip install -e '.[dist]'") from exc
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise LaserlineError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        client.run(one_thread_per_worker)
        keys = [f"{key}-shard-{k:05d}" for k in todo]
        futures = client.map(work, [tasks[k] for k in todo], key=keys, pure=False)
        index = {f.key: k for f, k in zip(futures, todo)}
        for fut in dask_as_completed(futures):
            record(index[fut.key], fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
