"""Speed of `prep-nyu` at 640x480: time per frame by stage, and whole-run throughput.

    python benchmarks/prep_nyu.py --frames 64 [--workers 2]

Runs prep on synthetic frames twice: with one worker (per-stage times: read, normals, gravity,
floor, scan, render, write) and with --workers (throughput). The baseline, measured in the same
run on the same frames, is the I/O alone: reading every frame and writing the same shards with
no geometry. Prints the ratio to it, the projection for NYU's 1449 labeled frames, and the
per-frame-per-core figure against the 250 ms target.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from laserline.datasets.nyu import NyuLabeled
from laserline.datasets.synthetic import synth_nyu
from laserline.prep.nyu import NyuPrepOptions, prep_nyu
from laserline.records.writer import write_shard


def io_only(mat: Path, out: Path, shard_size: int) -> float:
    """Read every frame and write shards of rgb/depth/raw_depth/reference-sized arrays."""
    reader = NyuLabeled(mat)
    out.mkdir()
    t0 = time.perf_counter()
    for k, start in enumerate(range(0, len(reader), shard_size)):
        frames = [reader.frame(i) for i in range(start, min(len(reader), start + shard_size))]
        write_shard(out / f"shard-{k:05d}.h5", {
            "rgb": np.stack([f.rgb for f in frames]),
            "depth": np.stack([f.depth_m for f in frames]),
            "raw_depth": np.stack([f.raw_depth_m for f in frames]),
            "reference": np.stack([f.depth_m for f in frames]),
        })
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--shard-size", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_nyu(tmp / "data", frames=args.frames, seed=args.seed)
        mat = tmp / "data" / "nyu_depth_v2_labeled.mat"
        opts = NyuPrepOptions(shard_size=args.shard_size)
        io_s = io_only(mat, tmp / "io", args.shard_size)
        one = prep_nyu(mat, tmp / "one", opts, workers=1, progress=False)
        many = prep_nyu(mat, tmp / "many", opts, workers=args.workers, progress=False)
    n = args.frames
    done = n - len(one.skipped)
    print(f"{n} synthetic frames at 640x480, laser 0.80 m, shard size {args.shard_size}, {os.cpu_count()} cores")
    print("per frame, one worker (ms): " + ", ".join(f"{k} {1000 * v / done:.1f}" for k, v in one.timings_s.items())
          + f"; total {1000 * sum(one.timings_s.values()) / done:.1f}")
    per_core = one.wall_s / n
    print(f"one worker: {1000 * per_core:.0f} ms per frame (target <= 250 ms per frame per core: {per_core / 0.25:.2f} of it)")
    print(f"{args.workers} workers: {n / many.wall_s:.2f} frames/s, {1000 * many.wall_s / n:.0f} ms per frame wall; "
          f"1449 labeled frames projected {1449 * many.wall_s / n:.0f} s (target 180 s)")
    print(f"baseline, I/O only (read + write, no geometry): {1000 * io_s / n:.0f} ms per frame; "
          f"prep / I/O = {one.wall_s / io_s:.1f}x")


if __name__ == "__main__":
    main()
