"""Speed of `prep-nyu` at 640x480: time per frame by stage, an older commit's tree against today's, and throughput.

    python benchmarks/prep_nyu.py --frames 32 [--workers 2] [--repeats 3] [--before 8f4db17] [--clock cpu|wall]

Synthetic labeled frames (made once, by today's tree) are prepared with one worker by ``--before``
(default 8f4db17, the last commit before issue 11's speed work; checked out into a temporary git
worktree) and by today's tree, each in a fresh Python process (benchmarks/_prep_child.py) with one
thread, alternating, --repeats times each, so both see the same machine load and pay the same
start-up; printed are the per-stage medians of each tree's PrepSummary.timings_s (CPU time by
default: --clock). The baseline, measured in the same run on the same frames and alternating with
them, is today's I/O alone: reading every frame and writing shards of rgb/depth/raw_depth/reference-
sized arrays with no geometry. Then today's tree with --workers processes for the throughput and
the projection for NYU's 1449 labeled frames. Also printed: bytes per sample, and how far the
answers moved (gravity, camera height, reference) between the two trees' shards.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

from _compare import (
    BEFORE_ISSUE11,
    REPO,
    bytes_per_sample,
    compare_answers,
    median_stages,
    older_tree,
    run_child,
    stage_table,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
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
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from laserline.synth.nyu import synth_nyu

    n = args.frames
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_nyu(tmp / "data" / "nyu", frames=n, seed=args.seed)
        with older_tree(args.before, tmp) as (old, rev):
            runs: dict[str, list[dict]] = {"before": [], "today": [], "io": []}
            for rep in range(args.repeats):
                for name, root in (("before", old), ("today", REPO)):
                    runs[name].append(
                        run_child(root, "nyu", tmp / "data", tmp / f"{name}-{rep}", args.clock, 1, args.shard_size)
                    )
                runs["io"].append(
                    run_child(REPO, "io-nyu", tmp / "data", tmp / f"io-{rep}", args.clock, 1, args.shard_size)
                )
        many = run_child(REPO, "nyu", tmp / "data", tmp / "many", "wall", args.workers, args.shard_size)
        answers = compare_answers(tmp / "before-0", tmp / "today-0")
        size = {name: bytes_per_sample(tmp / f"{name}-0", runs[name][0]["samples"]) for name in ("before", "today")}
    before, after = (median_stages([r["stages"] for r in runs[k]]) for k in ("before", "today"))
    total_b, total_a = (statistics.median(r["total_s"] for r in runs[k]) for k in ("before", "today"))
    io = statistics.median(r["io_s"] for r in runs["io"])
    print(
        f"{n} synthetic frames at 640x480, laser 0.80 m, shard size {args.shard_size}, {os.cpu_count()} cores, "
        f"{args.repeats} interleaved repeats, {args.clock} time, one thread; before = {rev}"
        f"{'' if rev == args.before else f' ({args.before})'}, after = today's tree"
    )
    print("\n".join(stage_table(before, after, n)))
    print(
        f"one worker, {args.clock}: before {1000 * total_b / n:.0f} ms per frame, after {1000 * total_a / n:.0f} ms "
        f"(goal <= 75 ms per frame per core: {total_a / n / 0.075:.2f} of it)"
    )
    print(
        f"I/O only (today's tree: read + write, no geometry): {1000 * io / n:.0f} ms per frame; "
        f"prep / I/O: before {total_b / io:.1f}x, after {total_a / io:.1f}x (goal <= 1.5x)"
    )
    print(
        f"writing a sample: before {1000 * before.get('write', 0) / n:.1f} ms, after "
        f"{1000 * after.get('write', 0) / n:.1f} ms (goal <= 20 ms); disk per sample: before "
        f"{size['before'] / 1e6:.3f} MB, after {size['today'] / 1e6:.3f} MB"
    )
    print(f"answers, after vs before: {answers.line('before', 'after')}")
    print(
        f"{args.workers} workers (today): {n / many['total_s']:.2f} frames/s, {1000 * many['total_s'] / n:.0f} ms "
        f"per frame wall; 1449 labeled frames projected {1449 * many['total_s'] / n:.0f} s"
    )


if __name__ == "__main__":
    main()
