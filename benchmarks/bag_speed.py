"""Reading speed of robot bags: `prep-bag` and `predict --bag` frames per second, per storage format.

    python benchmarks/bag_speed.py --seconds 10 [--formats ros1,ros2,mcap] [--size 320x240]

A synthetic bag (laserline.datasets.synthetic_bag: 30 Hz colour + depth with their camera
infos, 40 Hz Hokuyo scans, 100 Hz IMU, 50 Hz TF and odometry; 10 s is about 3,650 messages)
is written once per format. For each format, in the same run: the baseline is reading alone
(index the bag, then fetch and decode every colour image and depth image, no geometry);
then frames read (decoded, undistorted, registered, scan deskewed through TF); prep-bag with one
worker (records written); predict --bag with a tiny model trained for 2 iterations on those
records (CPU). Each is printed as frames/s and as a ratio to the reading baseline.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from laserline.datasets.bag import BagFrameSource, BagOptions, BagTopics, _fetch, index_bag
from laserline.datasets.ros_messages import decode_colour, decode_depth
from laserline.datasets.synthetic_bag import synth_bag
from laserline.prep.bag import BagPrepOptions, prep_bag

TOPICS = BagTopics("/camera/color/image_raw", "/scan", depth="/camera/depth/image_rect_raw", imu="/imu/data")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--formats", default="ros1,ros2,mcap")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    formats = tuple(args.formats.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        paths = synth_bag(tmp / "bags", formats, seconds=args.seconds, seed=args.seed, size=(w, h))
        print(f"synthetic bag, {args.seconds:g} s at {w}x{h}, written in {time.perf_counter() - t0:.1f} s")
        for fmt in formats:
            bag = paths[fmt]
            options = BagOptions(TOPICS, floor_frame="base_link")
            t0 = time.perf_counter()
            ix = index_bag(bag, options)
            t_index = time.perf_counter() - t0
            n = len(ix.frames)
            t0 = time.perf_counter()
            for f in ix.frames:  # the baseline: the messages alone
                decode_colour(_fetch(ix.path, f.image))
                decode_depth(_fetch(ix.path, f.depth))
            t_io = time.perf_counter() - t0 + t_index
            src = BagFrameSource([ix])
            t0 = time.perf_counter()
            for i in range(len(src)):
                src.frame(i)
            t_frames = time.perf_counter() - t0 + t_index
            t0 = time.perf_counter()
            summary = prep_bag([bag], tmp / f"rec-{fmt}", BagPrepOptions(options, sizes=((64, 48),)), progress=False)
            t_prep = time.perf_counter() - t0
            assert summary.samples_written == n, summary.lines()
            from laserline.model.predict_bag import predict_bag
            from laserline.model.train import CONFIGS, train

            ck = train([str(tmp / f"rec-{fmt}")], tmp / f"model-{fmt}", CONFIGS["tiny"], iters=2, progress=False)
            t0 = time.perf_counter()
            result = predict_bag(ck, [bag], options, tmp / f"pred-{fmt}")
            t_pred = time.perf_counter() - t0
            assert len(result.written) == n
            print(f"{fmt:>5}: {n} frames; index {t_index:.2f} s | read only {n / t_io:6.1f} frames/s | "
                  f"frames {n / t_frames:6.1f} frames/s ({t_frames / t_io:.2f}x read) | prep-bag {n / t_prep:6.1f} "
                  f"frames/s ({t_prep / t_io:.2f}x read) | predict --bag {n / t_pred:6.1f} frames/s ({t_pred / t_io:.2f}x read)")


if __name__ == "__main__":
    main()
