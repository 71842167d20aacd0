"""Helpers of the prep benchmarks: an older commit's tree beside today's (a git worktree), prep run
in a fresh process per tree (benchmarks/_prep_child.py), per-stage medians, bytes per sample, and
the answers of two record sets compared."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401  (the shards' codec)
import numpy as np

REPO = Path(__file__).resolve().parents[1]
CHILD = Path(__file__).with_name("_prep_child.py")
BEFORE_ISSUE11 = "8f4db17"  # the last commit before issue 11's speed work (a2b70eb, its first pass)


@contextmanager
def clock(kind: str) -> Iterator[None]:
    """With kind "cpu", time.perf_counter reads this process's CPU time (time.process_time)
    while the block runs, so prep's own stage timers count the CPU each stage used: on a machine
    shared with other jobs, wall time also counts the time the process waited for a core (but
    CPU time leaves out waiting for the disk). "wall" leaves the clock alone."""
    if kind == "wall":
        yield
        return
    saved = time.perf_counter
    time.perf_counter = time.process_time
    try:
        yield
    finally:
        time.perf_counter = saved


@contextmanager
def older_tree(rev: str, parent: Path) -> Iterator[tuple[Path, str]]:
    """Check ``rev`` out into a temporary detached git worktree under ``parent``; yields (its root,
    its short hash). Exits with git's message if the revision is unknown; removed afterwards."""
    root = parent / "before-tree"
    r = subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(root), rev], capture_output=True, text=True
    )
    if r.returncode:
        sys.exit(f"--before {rev}: {r.stderr.strip() or 'git worktree add failed'}")
    try:
        short = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        yield root, short
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(root)], capture_output=True)


def run_child(
    root: Path, job: str, data: Path, out: Path, clock_kind: str, workers: int = 1, shard_size: int = 16
) -> dict:
    """Run ``job`` of benchmarks/_prep_child.py with the tree at ``root`` in a fresh Python process;
    returns the JSON it prints (see there)."""
    args = [sys.executable, str(CHILD), str(root), job, str(data), str(out), clock_kind, str(workers), str(shard_size)]
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"{job} with the tree {root} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def median_stages(timings: list[dict[str, float]]) -> dict[str, float]:
    """Per stage (in the order first seen), the median of the runs' seconds (0 where a run lacks it)."""
    stages = list(dict.fromkeys(k for t in timings for k in t))
    return {k: statistics.median(t.get(k, 0.0) for t in timings) for k in stages}


def bytes_per_sample(directory: Path, samples: int) -> float:
    return sum(p.stat().st_size for p in directory.rglob("*.h5")) / max(1, samples)


@dataclass
class Answers:
    """Largest differences between two record sets of the same frames: gravity (deg), camera height
    (mm), reference (mm), the other arrays that differ, and the columns only one set has."""

    gravity_deg: float = 0.0
    camera_height_mm: float = 0.0
    reference_mm: float = 0.0
    differ: set[str] = field(default_factory=set)
    only_a: set[str] = field(default_factory=set)
    only_b: set[str] = field(default_factory=set)

    def line(self, a: str, b: str) -> str:
        """One line: the differences, then which columns only one of the sets (named a and b) has."""
        text = (
            f"gravity {self.gravity_deg:.2e} deg, camera height {self.camera_height_mm:.2e} mm, reference "
            f"{self.reference_mm:.2e} mm (limits 0.01 deg, 0.01 mm); other arrays identical: {not self.differ}"
            + (f" (differ: {', '.join(sorted(self.differ))})" if self.differ else "")
        )
        for name, only in ((a, self.only_a), (b, self.only_b)):
            if only:
                text += f"; only {name} has {', '.join(sorted(only))}"
        return text


def compare_answers(a: Path, b: Path) -> Answers:
    """Compare the shards of two record sets of the same frames (see Answers); "quality" is left out."""
    worst = Answers()
    for pa in sorted(a.glob("shard-*.h5")):
        with h5py.File(pa, "r") as fa, h5py.File(b / pa.name, "r") as fb:
            worst.only_a |= set(fa) - set(fb)
            worst.only_b |= set(fb) - set(fa)
            for k in sorted(set(fa) & set(fb)):
                x, y = fa[k][()], fb[k][()]
                if k == "gravity_cam":
                    x, y = x.astype(np.float64), y.astype(np.float64)
                    angle = np.arctan2(np.linalg.norm(np.cross(x, y), axis=1), np.sum(x * y, axis=1))
                    worst.gravity_deg = max(worst.gravity_deg, float(np.degrees(angle).max()))
                elif k == "camera_height_m":
                    worst.camera_height_mm = max(worst.camera_height_mm, _max_mm(x, y))
                elif k.startswith("reference"):
                    worst.reference_mm = max(worst.reference_mm, _max_mm(x, y))
                elif k != "quality" and not _same(x, y):
                    worst.differ.add(k)
    return worst


def _max_mm(x: np.ndarray, y: np.ndarray) -> float:
    return 1000 * float(np.nanmax(np.abs(x.astype(np.float64) - y), initial=0.0))


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    return x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype.kind == "f" and y.dtype.kind == "f")


def stage_table(before: dict[str, float], after: dict[str, float], frames: int) -> list[str]:
    """Rows 'stage  before ms  after ms  ratio' per frame (the stages of either run)."""
    rows = [f"{'stage':14s} {'before':>9s} {'after':>9s}  (ms per frame, median of the repeats)"]
    for k in dict.fromkeys([*before, *after]):
        b, a = 1000 * before.get(k, 0.0) / frames, 1000 * after.get(k, 0.0) / frames
        rows.append(f"{k:14s} {b:9.1f} {a:9.1f}  {_ratio(b, a)}")
    tb, ta = 1000 * sum(before.values()) / frames, 1000 * sum(after.values()) / frames
    rows.append(f"{'total':14s} {tb:9.1f} {ta:9.1f}  {_ratio(tb, ta)}")
    return rows


def _ratio(b: float, a: float) -> str:
    return f"{b / a:5.1f}x" if a else "    -"


def prep_arguments(description: str) -> argparse.Namespace:
    """The options prep_nyu.py and prep_kitti.py share."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--shard-size", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--before", default=BEFORE_ISSUE11, help="the older commit to compare with (any git revision)")
    ap.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        default="cpu",
        help="what the one-worker runs count: each process's CPU time (default; robust to other jobs "
        "on the machine, leaves out waiting for the disk) or wall time",
    )
    return ap.parse_args()


@dataclass
class PrepMeasurement:
    """One benchmark run of a prep job: per-stage medians and totals (seconds) of the older tree
    ("before") and today's, today's I/O alone, today's run with several workers, the two trees'
    answers compared and their bytes per sample."""

    rev: str
    before: dict[str, float]
    after: dict[str, float]
    total_before_s: float
    total_after_s: float
    io_s: float
    many_s: float
    answers: Answers
    bytes_per_sample: dict[str, float]


def measure_prep(job: str, args: argparse.Namespace, make_data: Callable[[Path], None]) -> PrepMeasurement:
    """``job`` ("nyu" | "kitti") of benchmarks/_prep_child.py on the data ``make_data(folder)``
    writes: one worker, the older tree and today's alternating ``--repeats`` times, today's I/O
    alone beside them, then today's tree with ``--workers``."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        make_data(tmp / "data")
        with older_tree(args.before, tmp) as (old, rev):
            runs: dict[str, list[dict]] = {"before": [], "today": [], "io": []}
            for rep in range(args.repeats):
                for name, root in (("before", old), ("today", REPO)):
                    runs[name].append(
                        run_child(root, job, tmp / "data", tmp / f"{name}-{rep}", args.clock, 1, args.shard_size)
                    )
                runs["io"].append(
                    run_child(REPO, f"io-{job}", tmp / "data", tmp / f"io-{rep}", args.clock, 1, args.shard_size)
                )
        many = run_child(REPO, job, tmp / "data", tmp / "many", "wall", args.workers, args.shard_size)
        answers = compare_answers(tmp / "before-0", tmp / "today-0")
        size = {name: bytes_per_sample(tmp / f"{name}-0", runs[name][0]["samples"]) for name in ("before", "today")}
    before, after = (median_stages([r["stages"] for r in runs[k]]) for k in ("before", "today"))
    total_b, total_a = (statistics.median(r["total_s"] for r in runs[k]) for k in ("before", "today"))
    io = statistics.median(r["io_s"] for r in runs["io"])
    return PrepMeasurement(rev, before, after, total_b, total_a, io, many["total_s"], answers, size)
