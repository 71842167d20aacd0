"""Run per-shard tasks into a record set: resume, refuse foreign output, manifest written last.

A job is a list of shard tasks plus the job's identity (``params`` and ``source``). Each task
writes one base shard (and one shard per overlay set) and returns its entries; the partial
manifest is updated after every shard, so a killed run resumes where it stopped, keeping the
shards whose sha256 still matches. Identical inputs give identical bytes, so a resumed run
equals an uninterrupted one.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Callable

from threadpoolctl import threadpool_limits

from .. import __version__
from ..errors import LaserlineError, OutputDirectoryError
from ..records.manifest import MANIFEST_NAME, PARTIAL_NAME, SCHEMA_VERSION, Manifest, file_sha256, fingerprint

__all__ = ["run_shard_job", "shard_name", "check_output_directory"]

_ALLOWED_LEFTOVERS = re.compile(r"^(shard-\d{5}\.h5(\.tmp)?|manifest(\.partial)?\.json(\.tmp)?|laser-[0-9.]+m|previews)$")


def shard_name(k: int) -> str:
    return f"shard-{k:05d}.h5"


def _describe(m: dict) -> str:
    return f"dataset {m.get('dataset')!r}, split {m.get('split')!r}, fingerprint {str(m.get('fingerprint'))[:12]}"


def check_output_directory(out: Path, job_fingerprint: str) -> dict[int, dict]:
    """Shards already done for this job (index -> entry), after checking out holds nothing foreign."""
    if not out.exists():
        return {}
    if not out.is_dir():
        raise OutputDirectoryError(f"{out}: exists and is not a directory")
    for name in (MANIFEST_NAME, PARTIAL_NAME):
        if (out / name).exists():
            m = Manifest.load(out, name)
            if m.get("fingerprint") != job_fingerprint:
                raise OutputDirectoryError(
                    f"{out}: holds another job's records ({_describe(m)}); these inputs and options have fingerprint "
                    f"{job_fingerprint[:12]}. Choose another --out, or delete the directory to rebuild it."
                )
            done = {}
            for k, entry in enumerate(m.get("shards", [])):
                if entry is None:
                    continue
                files = [out / entry["file"]] + [out / o["file"] for o in entry.get("overlays", [])]
                sums = [entry["sha256"]] + [o["sha256"] for o in entry.get("overlays", [])]
                if all(p.exists() and file_sha256(p) == s for p, s in zip(files, sums)):
                    done[k] = entry
            return done
    foreign = sorted(p.name for p in out.iterdir() if not _ALLOWED_LEFTOVERS.match(p.name))
    if foreign:
        raise OutputDirectoryError(
            f"{out}: not empty and not a laserline record set (holds {', '.join(foreign[:5])}); choose another --out"
        )
    return {}


def _one_thread_per_worker() -> None:
    """Worker processes already use every core between them: one BLAS and OpenCV thread each.

    Without this, each worker keeps OpenBLAS's thread pool, whose threads spin against the
    other workers' (measured: 2 workers slower than 1)."""
    import cv2

    cv2.setNumThreads(1)
    threadpool_limits(1)


def _run_on_dask(worker, tasks, todo, scheduler, workers, job_fp, record, bar, frames_per_task) -> None:
    """The per-shard tasks on a Dask cluster, recorded as they finish (resume works the same)."""
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_as_completed
    except ImportError as exc:
        raise LaserlineError("--executor dask needs dask.distributed: pip install -e '.[dist]'") from exc
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise LaserlineError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        client.run(_one_thread_per_worker)
        keys = [f"laserline-{job_fp[:12]}-shard-{k:05d}" for k in todo]
        futures = client.map(worker, [tasks[k] for k in todo], key=keys, pure=False)
        index = {f.key: k for f, k in zip(futures, todo)}
        for fut in dask_as_completed(futures):
            k = index[fut.key]
            record(k, fut.result())
            if bar:
                bar.update(frames_per_task[k] if frames_per_task else 1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_shard_job(
    out: str | os.PathLike,
    tasks: list[Any],
    worker: Callable[[Any], dict],
    manifest_fields: dict,
    overlays: dict[str, dict] | None = None,
    workers: int = 1,
    progress: bool = True,
    frames_per_task: list[int] | None = None,
    executor: str = "process",
    scheduler: str | None = None,
) -> tuple[Manifest, dict]:
    """Run ``worker(task)`` for every task not already done; write manifests; return (manifest, stats).

    manifest_fields: dataset, split, image_size, sizes, params, source (params + source are
    fingerprinted). worker(task) returns {"file", "samples", "sha256", "skipped", "flagged",
    "timings_s", "overlays": [{"file", "sha256"}, ...]}; task k writes shard k.
    overlays: {subdir: extra manifest fields} of the overlay sets the tasks also write.
    executor: "process" (``workers`` local processes; 1 = in this process) or "dask": the same
    tasks on a Dask distributed cluster at ``scheduler`` (an address such as tcp://host:8786;
    None starts a local cluster of ``workers`` processes). Dask workers write the shards
    themselves, so ``out`` must be a path they share; this process writes the manifests.
    """
    if executor not in ("process", "dask"):
        raise ValueError(f"executor must be process or dask, got {executor!r}")
    out = Path(out)
    job_fp = fingerprint({"params": manifest_fields["params"], "source": manifest_fields["source"]})
    done = check_output_directory(out, job_fp)
    out.mkdir(parents=True, exist_ok=True)
    for sub in overlays or {}:
        (out / sub).mkdir(exist_ok=True)
    base = {
        "schema_version": SCHEMA_VERSION,
        "kind": "base",
        "laserline_version": __version__,
        "fingerprint": job_fp,
        **manifest_fields,
    }
    entries: list[dict | None] = [done.get(k) for k in range(len(tasks))]
    todo = [k for k in range(len(tasks)) if entries[k] is None]
    stats = {"reused_shards": len(tasks) - len(todo), "timings_s": {}, "wall_s": 0.0}
    t0 = time.perf_counter()

    def record(k: int, entry: dict) -> None:
        timings = entry.pop("timings_s", {})
        for key, v in timings.items():
            stats["timings_s"][key] = stats["timings_s"].get(key, 0.0) + v
        entries[k] = entry
        Manifest({**base, "shards": entries}).save(out, PARTIAL_NAME)

    bar = None
    if progress and todo:
        from tqdm import tqdm

        total = sum(frames_per_task[k] for k in todo) if frames_per_task else len(todo)
        bar = tqdm(total=total, unit="frame" if frames_per_task else "shard", desc=f"prep {out.name}")
    try:
        # One BLAS thread per process: the workers share the cores.
        with threadpool_limits(1):
            if executor == "dask":
                _run_on_dask(worker, tasks, todo, scheduler, workers, job_fp, record, bar, frames_per_task)
            elif workers <= 1:
                for k in todo:
                    record(k, worker(tasks[k]))
                    if bar:
                        bar.update(frames_per_task[k] if frames_per_task else 1)
            else:
                # spawn, not fork: a forked child inherits locks held by the parent's threads
                # (open3d's, OpenBLAS's) and can hang; spawned workers start clean.
                context = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread_per_worker) as pool:
                    futures = {pool.submit(worker, tasks[k]): k for k in todo}
                    for fut in as_completed(futures):
                        k = futures[fut]
                        record(k, fut.result())
                        if bar:
                            bar.update(frames_per_task[k] if frames_per_task else 1)
    finally:
        if bar:
            bar.close()
    stats["wall_s"] = time.perf_counter() - t0

    shards = [dict(e) for e in entries]  # type: ignore[arg-type]
    for j, (sub, fields) in enumerate((overlays or {}).items()):
        om = Manifest(
            {
                "schema_version": SCHEMA_VERSION,
                "kind": "overlay",
                "laserline_version": __version__,
                "dataset": base["dataset"],
                "split": base["split"],
                "image_size": base["image_size"],
                "sizes": base["sizes"],
                "base": {"fingerprint": job_fp, "path": ".."},
                "fingerprint": fingerprint({"base": job_fp, **fields}),
                **fields,
                "shards": [
                    {
                        "file": s["overlays"][j]["file"].split("/", 1)[1],
                        "samples": s["samples"],
                        "sha256": s["overlays"][j]["sha256"],
                        "empty_scans": s["overlays"][j].get("empty_scans", []),
                    }
                    for s in shards
                ],
                "samples": sum(s["samples"] for s in shards),
            }
        )
        om.save(out / sub)
    manifest = Manifest(
        {
            **base,
            "shards": shards,
            "overlays": sorted(overlays or {}),
            "samples": sum(s["samples"] for s in shards),
        }
    )
    manifest.save(out)
    if (out / PARTIAL_NAME).exists():
        os.remove(out / PARTIAL_NAME)
    return manifest, stats
