"""The one prep job: frames from any FrameSource -> a sample maker -> shards + manifest.

A job is a FrameSource, its frames cut into shards (lists of source indices), and a sample
maker (``SampleMaker``: Frame -> ``records.schema.Sample``, raising FrameError to skip a frame).
``prep_shard`` is the one worker: for each frame of its shard it reads the frame, makes the
sample, turns it into columns by the schema and writes the shard (plus one shard per further
laser, in the overlay sets). ``run_prep`` runs the shards not already done (prep.executors: in
this process, in local processes or on a Dask cluster), updating the partial manifest after
each, so a killed run resumes where it stopped (prep.resume); identical inputs give identical
bytes, so a resumed run equals an uninterrupted one. The manifests are written last.

The same job writes an overlay of an existing record set (``layer`` SWEEP: the height sweep),
one shard beside each of the base set's, from a source that reads the base's samples.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from ..errors import FrameError
from ..geometry.camera import Size
from ..geometry.reference import ReferenceSpec
from ..outputs import make_output_dir, removed_if_failed
from ..records.inputs import InputFiles, identify_inputs, write_listing
from ..records.lock import output_lock
from ..records.manifest import PARTIAL_NAME, BaseRef, Manifest, OverlayShard, ShardEntry, SkippedFrame, fingerprint
from ..records.schema import COLUMNS, Layer, pack_columns, scan_columns, split_column_name
from ..records.writer import write_shard
from ..sources.frame import FrameSource
from .executors import EXECUTORS, run_tasks
from .resume import check_output_directory, remove_stale_temporaries
from .summary import JobStats, Timings

__all__ = [
    "SampleMaker",
    "Timings",
    "ShardTask",
    "ShardResult",
    "prep_shard",
    "run_prep",
    "shard_name",
    "plan_shards",
    "check_shard_memory",
]


def shard_name(k: int) -> str:
    return f"shard-{k:05d}.h5"


class SampleMaker(Protocol):
    """Frame -> Sample for one dataset. Picklable (sent to worker processes with the task).

    sizes: the resized copies every sample carries; spec: the reference recipe (written into
    the manifest; None for an overlay that makes no reference); beam_grid(): (angle_min_rad,
    angle_increment_rad, count, full_circle) of the scans, stored once per shard (None: the
    shards have no scan columns). An overlay's maker (layer SWEEP) returns anything with
    ``columns(0, sizes)`` and names its columns in ``column_names()``."""

    sizes: tuple[Size, ...]
    spec: ReferenceSpec | None

    def __call__(self, frame: Any, timings: Timings) -> Any: ...

    def beam_grid(self) -> tuple[float, float, int, bool] | None: ...


@dataclass(frozen=True)
class ShardTask:
    """Shard ``shard`` of a job: the frames of ``source`` (already the shard's subset) made into
    samples by ``maker`` and written under ``out``; laser k >= 1 goes to ``overlay_dirs[k - 1]``.
    ``layer``: BASE (a base set's shard, with what prep found) or an overlay's (rows only)."""

    source: FrameSource
    maker: SampleMaker
    out: str
    shard: int
    overlay_dirs: tuple[str, ...] = ()
    layer: Layer = Layer.BASE


@dataclass(frozen=True)
class ShardResult:
    """What a worker hands back: the shard's manifest entry and its seconds per stage."""

    entry: ShardEntry
    timings_s: Mapping[str, float]


@dataclass
class _Found:
    """What a shard's samples say of themselves (a base set's entry lists it)."""

    skipped: list[SkippedFrame]
    flagged: list[str]
    scenes: set[str]
    empty_scans: list[list[str]]
    image_size: tuple[int, int] | None = None


def _made_rows(task: ShardTask, timings: Timings) -> tuple[list[list[dict]], _Found]:
    """Each frame of the shard read and made, as rows of columns per layer (base, overlays)."""
    layers = 1 + len(task.overlay_dirs)
    rows: list[list[dict]] = [[] for _ in range(layers)]
    found = _Found([], [], set(), [[] for _ in task.overlay_dirs])
    for i in range(len(task.source)):
        try:
            with timings.stage("read"):
                frame = task.source.frame(i)
            sample = task.maker(frame, timings)
        except FrameError as exc:
            found.skipped.append(SkippedFrame(exc.frame_id, str(exc.reason), exc.problem))
            continue
        with timings.stage("pack"):
            for k in range(layers):
                rows[k].append(sample.columns(k, task.maker.sizes))
        if task.layer == Layer.BASE:
            for k in range(1, layers):
                if sample.lasers[k].maps is None:
                    found.empty_scans[k - 1].append(sample.frame_id)
            found.flagged.extend(str(f) for f in sample.quality.get("flags", ()))
            found.scenes.add(sample.scene)
            found.image_size = (sample.camera.width, sample.camera.height)
    return rows, found


def prep_shard(task: ShardTask) -> ShardResult:
    """The worker: read, make, pack and write one shard (and its overlays' twins)."""
    timings = Timings()
    rows, found = _made_rows(task, timings)
    grid = task.maker.beam_grid()
    angles = scan_columns(*grid) if grid is not None else {}
    out, name = Path(task.out), shard_name(task.shard)
    with timings.stage("write"):
        sha = write_shard(out / name, pack_columns(rows[0], angles), shared=tuple(angles))
        overlays = []
        for k, sub in enumerate(task.overlay_dirs, start=1):
            osha = write_shard(out / sub / name, pack_columns(rows[k], angles), shared=tuple(angles))
            overlays.append(OverlayShard(f"{sub}/{name}", osha, tuple(found.empty_scans[k - 1])))
    if task.layer != Layer.BASE:
        return ShardResult(ShardEntry(name, len(rows[0]), sha), dict(timings))
    columns = tuple(sorted([*rows[0][0], *angles])) if rows[0] else ()
    entry = ShardEntry(
        name,
        len(rows[0]),
        sha,
        tuple(found.skipped),
        tuple(found.flagged),
        tuple(overlays),
        found.image_size,
        tuple(sorted(found.scenes)),
        columns,
    )
    return ShardResult(entry, dict(timings))


def check_shard_memory(
    image_size: tuple[int, int], sizes: Sequence[Size], lasers: int, shard_size: int, option: str = "--size"
) -> None:
    """Refuse a job whose shard would not fit in half this machine's memory: a shard's samples
    are held until it is written (rgb 3 + depth 4 + raw depth 4 bytes a pixel, + 4 per laser's
    reference, at full resolution and at each size; twice: the samples, and the shard built in
    memory from them, which compression keeps smaller)."""
    pixels = image_size[0] * image_size[1] + sum(s.width * s.height for s in sizes)
    need = 2 * shard_size * pixels * (11 + 4 * lasers)
    try:
        have = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return
    if need > have / 2:
        raise ValueError(
            f"{option} and --shard-size: a shard of {shard_size} samples at these sizes needs about "
            f"{need / 2**30:.1f} GiB, over half this machine's {have / 2**30:.1f} GiB; use smaller sizes "
            f"or a smaller --shard-size"
        )


def plan_shards(n: int, shard_size: int, group: Callable[[int], str] | None = None) -> list[list[int]]:
    """Indices 0..n-1 cut into shards of at most ``shard_size``; with ``group``, a shard never
    mixes two groups (KITTI: drives, whose image sizes differ)."""
    if shard_size < 1:
        raise ValueError(f"shard_size must be >= 1, got {shard_size}")
    chunks: list[list[int]] = []
    for i in range(n):
        if not chunks or len(chunks[-1]) == shard_size or (group is not None and group(chunks[-1][-1]) != group(i)):
            chunks.append([])
        chunks[-1].append(i)
    return chunks


def run_prep(
    out: str | os.PathLike,
    source: FrameSource,
    shards: Sequence[Sequence[int]],
    maker: SampleMaker,
    fields: dict,
    overlays: dict[str, dict] | None = None,
    workers: int = 1,
    progress: bool = True,
    executor: str = "process",
    scheduler: str | None = None,
    inputs: Mapping[str, str | os.PathLike] | None = None,
    layer: Layer = Layer.BASE,
    base: BaseRef | None = None,
) -> tuple[Manifest, JobStats]:
    """Prepare every shard not already done; write the manifests; return (manifest, stats).

    shards: lists of source indices, one per shard, in order. fields: the manifest's optional
    fields by name (records.manifest.Manifest: dataset, split, image_size, sizes, params and
    source, ...; params + source + the reference spec are fingerprinted: they identify the job).
    overlays: {subdir: extra manifest fields}, one per laser after the first, in the lasers'
    order. executor: "process" (``workers`` local processes; 1 = in this process) or "dask" (the
    same tasks on a Dask cluster at ``scheduler``, or a local one of ``workers`` processes; Dask
    workers write the shards themselves, so ``out`` must be a path they share; this process
    writes the manifests). inputs: every file the job reads (label -> path): each is identified
    by its full sha256 (records.inputs; the listing ``inputs.json`` beside the records, which a
    resume also takes as its cache), the manifest's ``inputs`` names them all, the fingerprint
    covers their content, and a resume whose input content changed is refused naming the file.
    layer, base: an overlay job (SWEEP) writes one set, of that layer, naming its base set.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if (layer == Layer.BASE) != (base is None):
        raise ValueError("a base job names no base set; an overlay job names its own")
    out = Path(out)
    overlays = overlays or {}
    # the codecs are part of the job: shards of an older laserline, in other codecs, are never resumed
    # into a set whose manifest would then name codecs they are not in
    codecs = {c.name: c.stored_codec for c in COLUMNS.values()}
    identities = identify_inputs(inputs or {}, out if out.is_dir() else None)
    fields = {**fields, "inputs": identities.manifest_field()}
    job_fp = fingerprint(
        {
            "params": fields["params"],
            "source": fields["source"],
            "inputs": identities.digest(),
            "reference": None if maker.spec is None else maker.spec.to_dict(),
            "codecs": codecs,
        }
    )
    check_output_directory(out, job_fp, identities)  # refuse a foreign directory before creating anything
    created = make_output_dir(out)
    job = _Job(out, source, shards, maker, fields, overlays, job_fp, layer, base, identities)
    with removed_if_failed(out, created), output_lock(out):
        done = check_output_directory(out, job_fp, identities)  # again, now that no other job can change it
        remove_stale_temporaries(out, list(overlays))
        for sub in overlays:
            (out / sub).mkdir(exist_ok=True)
        manifest, stats = job.run(done, workers, progress, executor, scheduler)
    stats.inputs_hashed_bytes = identities.hashed_bytes
    return manifest, stats


@dataclass
class _Job:
    """One run of a job under its output lock: the tasks not done, the partial manifest after
    each, the manifests at the end."""

    out: Path
    source: FrameSource
    shards: Sequence[Sequence[int]]
    maker: SampleMaker
    fields: dict
    overlays: dict[str, dict]
    fingerprint: str
    layer: Layer
    base: BaseRef | None
    identities: InputFiles

    def manifest(
        self,
        entries: Sequence[ShardEntry | None],
        columns: Sequence[str],
        layer: Layer | None = None,
        fields: Mapping[str, Any] | None = None,
        job_fp: str | None = None,
        base: BaseRef | None = None,
    ) -> Manifest:
        return Manifest.build(
            layer or self.layer,
            self.fields if fields is None else fields,
            job_fp or self.fingerprint,
            list(entries),
            list(columns),
            self.maker.spec,
            base or self.base,
        )

    def run(
        self, done: dict[int, ShardEntry], workers: int, progress: bool, executor: str, scheduler: str | None
    ) -> tuple[Manifest, JobStats]:
        out, shards = self.out, self.shards
        tasks = [
            ShardTask(self.source.subset(idx), self.maker, str(out), k, tuple(self.overlays), self.layer)
            for k, idx in enumerate(shards)
        ]
        entries: list[ShardEntry | None] = [done.get(k) for k in range(len(tasks))]
        todo = [k for k in range(len(tasks)) if entries[k] is None]
        stats = JobStats(reused_shards=len(tasks) - len(todo), timings_s=Timings())
        t0 = time.perf_counter()
        bar = None
        if progress and todo:
            from tqdm import tqdm

            bar = tqdm(total=sum(len(shards[k]) for k in todo), unit="frame", desc=f"prep {out.name}")
        listed = []  # the inputs' listing goes beside the first partial manifest (never one without the other)

        def record(k: int, result: ShardResult) -> None:
            stats.timings_s.add(result.timings_s)
            entries[k] = result.entry
            if not listed:
                write_listing(out, self.identities)
                listed.append(True)
            self.manifest(entries, []).save(out, PARTIAL_NAME)
            if bar:
                bar.update(len(shards[k]))

        try:
            run_tasks(
                prep_shard, tasks, todo, record, executor, workers, scheduler, f"laserline-{self.fingerprint[:12]}"
            )
        finally:
            if bar:
                bar.close()
        stats.wall_s = time.perf_counter() - t0
        if not listed:
            write_listing(out, self.identities)
        return self.write_manifests([e for e in entries if e is not None]), stats

    def write_manifests(self, shards: list[ShardEntry]) -> Manifest:
        """The overlays' manifests, then the base's (or the one overlay's), then the partial one goes."""
        out = self.out
        if self.layer != Layer.BASE:
            manifest = self.manifest(shards, self.maker.column_names())
        else:
            columns = sorted({c for s in shards for c in s.columns})
            common = {k: self.fields[k] for k in ("dataset", "split", "image_size", "sizes") if k in self.fields}
            laser_columns = [c for c in columns if split_column_name(c)[0].layer == Layer.LASER]
            for j, (sub, extra) in enumerate(self.overlays.items()):
                twins = [
                    ShardEntry(
                        s.overlays[j].file.split("/", 1)[1],
                        s.samples,
                        s.overlays[j].sha256,
                        empty_scans=s.overlays[j].empty_scans,
                    )
                    for s in shards
                ]
                self.manifest(
                    twins,
                    laser_columns,
                    Layer.LASER,
                    {**common, **extra},
                    fingerprint({"base": self.fingerprint, **extra}),
                    BaseRef(self.fingerprint, ".."),
                ).save(out / sub)
            manifest = self.manifest(shards, columns, fields={**self.fields, "overlays": sorted(self.overlays)})
        manifest.save(out)
        if (out / PARTIAL_NAME).exists():
            os.remove(out / PARTIAL_NAME)
        return manifest
