"""Speed of `prep-kitti` at 1242x375: time per frame by stage, and throughput.

    python benchmarks/prep_kitti.py --frames 32 [--workers 2]

On synthetic streets (HDL-64E model, about 240k points a sweep): one worker for the per-stage
times (read, scan, render, ground_truth, write), then --workers for throughput. The baseline,
measured in the same run on the same frames, is the I/O alone (read the sweep and image, write
the same arrays). Target: 150 ms per frame per core.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from laserline.datasets.kitti import KittiDrive
from laserline.datasets.synthetic_streets import synth_kitti
from laserline.prep.kitti import KittiPrepOptions, kitti_frames, prep_kitti
from laserline.records.writer import write_shard


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_kitti(tmp / "raw", frames=args.frames, seed=args.seed)
        frames = kitti_frames(tmp / "raw", date="2011_09_26", drive="1")
        opts = KittiPrepOptions(shard_size=16)
        drive = KittiDrive(tmp / "raw", "2011_09_26", "0001")
        t0 = time.perf_counter()
        for k in range(0, args.frames, 16):
            fs = [f for _, _, f in frames[k : k + 16]]
            rgb = np.stack([drive.image(f) for f in fs])
            velo = [drive.velo(f) for f in fs]
            z = np.zeros((len(fs),) + rgb.shape[1:3], np.float32)
            write_shard(tmp / f"io-{k}.h5", {"rgb": rgb, "depth": z, "raw_depth": z, "reference": z + len(velo)})
        io_s = time.perf_counter() - t0
        one = prep_kitti(tmp / "raw", tmp / "one", frames, opts, workers=1, progress=False)
        many = prep_kitti(tmp / "raw", tmp / "many", frames, opts, workers=args.workers, progress=False)
    n = args.frames
    print(f"{n} synthetic street frames at 1242x375, ring collapse, 0.2 deg bins, {os.cpu_count()} cores")
    print("per frame, one worker (ms): " + ", ".join(f"{k} {1000 * v / n:.1f}" for k, v in one.timings_s.items()))
    print(f"one worker: {1000 * one.wall_s / n:.0f} ms per frame (target <= 150 ms per frame per core: "
          f"{one.wall_s / n / 0.150:.2f} of it)")
    print(f"{args.workers} workers: {n / many.wall_s:.2f} frames/s ({1000 * many.wall_s / n:.0f} ms per frame wall)")
    print(f"baseline, I/O only: {1000 * io_s / n:.0f} ms per frame; prep / I/O = {one.wall_s / io_s:.1f}x")


if __name__ == "__main__":
    main()
