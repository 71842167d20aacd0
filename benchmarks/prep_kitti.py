"""Speed of `prep-kitti` at 1242x375: time per frame by stage, an older commit's tree against today's, and throughput.

    python benchmarks/prep_kitti.py --frames 32 [--workers 2] [--repeats 3] [--before 8f4db17] [--clock cpu|wall]

On synthetic streets (HDL-64E model, about 240k points a sweep; made once, by today's tree): one
worker, ``--before`` (default 8f4db17, the last commit before issue 11's speed work; checked out
into a temporary git worktree) and today's tree, each in a fresh Python process
(benchmarks/_prep_child.py) with one thread, alternating, --repeats times each; per-stage medians
of each tree's PrepSummary.timings_s (CPU time by default: --clock). Then today's tree with
--workers for throughput. The baseline, measured in the same run on the same frames, is today's
I/O alone (read the sweep and image, write the same arrays). Also printed: bytes per sample and
how far the reference moved between the two trees' shards. Goal: 60 ms per frame per core.
"""

from __future__ import annotations

import os
import sys

from _compare import REPO, measure_prep, prep_arguments, stage_table


def main() -> None:
    args = prep_arguments(__doc__.split("\n")[0])
    sys.path.insert(0, str(REPO))
    from laserline.synth.streets import synth_kitti

    n = args.frames
    m = measure_prep("kitti", args, lambda data: synth_kitti(data / "kitti", frames=args.frames, seed=args.seed))
    before, after, rev, size, answers = m.before, m.after, m.rev, m.bytes_per_sample, m.answers
    total_b, total_a, io = m.total_before_s, m.total_after_s, m.io_s
    print(
        f"{n} synthetic street frames at 1242x375, ring collapse, 0.2 deg bins, {os.cpu_count()} cores, "
        f"{args.repeats} interleaved repeats, {args.clock} time, one thread; before = {rev}"
        f"{'' if rev == args.before else f' ({args.before})'}, after = today's tree"
    )
    print("\n".join(stage_table(before, after, n)))
    print(
        f"one worker, {args.clock}: before {1000 * total_b / n:.0f} ms per frame, after {1000 * total_a / n:.0f} ms "
        f"(issue 31's goal <= 40 ms per frame per core: {total_a / n / 0.040:.2f} of it)"
    )
    print(
        f"I/O only (today's tree): {1000 * io / n:.0f} ms per frame; prep / I/O: before {total_b / io:.1f}x, "
        f"after {total_a / io:.1f}x"
    )
    print(f"disk per sample: before {size['before'] / 1e6:.3f} MB, after {size['today'] / 1e6:.3f} MB")
    print(f"answers, after vs before: {answers.line('before', 'after')}")
    print(f"{args.workers} workers (today): {n / m.many_s:.2f} frames/s ({1000 * m.many_s / n:.0f} ms per frame wall)")


if __name__ == "__main__":
    main()
