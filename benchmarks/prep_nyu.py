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

import os
import sys

from _compare import REPO, measure_prep, prep_arguments, stage_table


def main() -> None:
    args = prep_arguments(__doc__.split("\n")[0])
    sys.path.insert(0, str(REPO))
    from laserline.synth.nyu import synth_nyu

    n = args.frames
    m = measure_prep("nyu", args, lambda data: synth_nyu(data / "nyu", frames=args.frames, seed=args.seed))
    before, after, rev, size, answers = m.before, m.after, m.rev, m.bytes_per_sample, m.answers
    total_b, total_a, io = m.total_before_s, m.total_after_s, m.io_s
    print(
        f"{n} synthetic frames at 640x480, laser 0.80 m, shard size {args.shard_size}, {os.cpu_count()} cores, "
        f"{args.repeats} interleaved repeats, {args.clock} time, one thread; before = {rev}"
        f"{'' if rev == args.before else f' ({args.before})'}, after = today's tree"
    )
    print("\n".join(stage_table(before, after, n)))
    print(
        f"one worker, {args.clock}: before {1000 * total_b / n:.0f} ms per frame, after {1000 * total_a / n:.0f} ms "
        f"(issue 31's goal <= 50 ms per frame per core: {total_a / n / 0.050:.2f} of it)"
    )
    print(
        f"I/O only (today's tree: read + write, no geometry): {1000 * io / n:.0f} ms per frame; "
        f"prep / I/O: before {total_b / io:.1f}x, after {total_a / io:.1f}x (issue 31's goal <= 3x)"
    )
    print(
        f"writing a sample: before {1000 * before.get('write', 0) / n:.1f} ms, after "
        f"{1000 * after.get('write', 0) / n:.1f} ms; disk per sample: before "
        f"{size['before'] / 1e6:.3f} MB, after {size['today'] / 1e6:.3f} MB"
    )
    print(f"answers, after vs before: {answers.line('before', 'after')}")
    print(
        f"{args.workers} workers (today): {n / m.many_s:.2f} frames/s, {1000 * m.many_s / n:.0f} ms "
        f"per frame wall; 1449 labeled frames projected {1449 * m.many_s / n:.0f} s"
    )


if __name__ == "__main__":
    main()
