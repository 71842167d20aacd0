"""The off-axis reference render by rows against the render by each pixel's bearing, in one run.

    python benchmarks/off_axis_render.py [--frames 16] [--bag-seconds 2] [--size 640x480] [--repeats 5]

The renders prep makes, captured from its own calls (the filtered scan, camera and R_level_cam of
each): synthetic KITTI streets at 1242x375 (a 1,800-beam ring, the Velodyne 0.27 m behind the
camera) and a synthetic robot bag at --size with its 64x48 copy (a 1,440-beam laser beside the
camera). Each sample's renders, in one thread, are timed both ways, alternating, --repeats times
(the median kept): today's (the chord bins of the view's bearings, each row's runs of pixels per
chord in closed form: reference._ChordBins.nearest_hits_by_rows) and the baseline, the same code
with every bin filled and every pixel's bin taken from its own bearing (as before the row sweep).
A sample's first render builds its chord bins, its others reuse them, as in prep. Printed: ms per
sample each way, the ratio, page faults per sample, and whether every depth is the same bit for bit.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from laserline.core.timings import Timings
from laserline.geometry import reference
from laserline.sources.bag.frames import BagFrameSource
from laserline.sources.bag.index import index_bag
from laserline.sources.bag.options import BagOptions, BagTopics
from laserline.sources.bag.prep import BagPrepOptions
from laserline.sources.kitti.prep import KittiPrepOptions, kitti_frames, kitti_source
from laserline.synth.bag.make import synth_bag
from laserline.synth.streets import synth_kitti


def captured_renders(make_samples) -> list[list[tuple]]:
    """Per sample, the (scan, camera, R, min_m, max_m) of each render_reference_depth call prep makes."""
    calls: list[tuple] = []
    real = reference.render_reference_depth

    def spy(scan, camera, R, min_depth_m=0.1, max_depth_m=10.0):
        calls.append((scan, camera, np.array(R), min_depth_m, max_depth_m))
        return real(scan, camera, R, min_depth_m, max_depth_m)

    reference.render_reference_depth = spy
    per_sample = []
    try:
        for make in make_samples:
            calls.clear()
            make()
            per_sample.append(list(calls))
    finally:
        reference.render_reference_depth = real
    return per_sample


def render_sample(calls: list[tuple], by_bearings: bool) -> list[np.ndarray]:
    """One sample's renders, its chord bins built anew (as for a new scan in prep)."""
    reference._last_chords = None
    real = reference._view_bearings
    if by_bearings:
        reference._view_bearings = lambda dx, dy: None
    try:
        return [reference.render_reference_depth(*c) for c in calls]
    finally:
        reference._view_bearings = real


def measure(name: str, samples: list[list[tuple]], repeats: int) -> None:
    times = {False: [], True: []}
    faults = {False: [], True: []}
    same = True
    for _ in range(repeats):
        for by_bearings in (True, False):
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            t0 = time.process_time()
            outs = [render_sample(calls, by_bearings) for calls in samples]
            times[by_bearings].append(time.process_time() - t0)
            faults[by_bearings].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
            if by_bearings:
                baseline = outs
            else:
                same &= all(np.array_equal(a, b) for o, p in zip(outs, baseline) for a, b in zip(o, p))
    n = len(samples)
    before, after = np.median(times[True]) / n * 1000, np.median(times[False]) / n * 1000
    shapes = sorted({c[1].height * c[1].width for calls in samples for c in calls}, reverse=True)
    print(
        f"{name}: {n} samples, {sum(len(c) for c in samples)} renders ({', '.join(map(str, shapes))} pixels) | "
        f"by bearings {before:.2f} ms per sample, by rows {after:.2f} ms ({before / after:.2f}x) | "
        f"page faults per sample {np.median(faults[True]) / n:.0f} -> {np.median(faults[False]) / n:.0f} | "
        f"same bits: {same}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=16, help="synthetic KITTI frames")
    ap.add_argument("--bag-seconds", type=float, default=2.0, help="length of the synthetic bag (30 frames/s)")
    ap.add_argument("--size", default="640x480", help="the bag's camera, WxH")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.frames < 1 or args.repeats < 1 or not 0 < args.bag_seconds < 3600:
        ap.error("--frames and --repeats must be at least 1, --bag-seconds between 0 and 3600 (exclusive)")
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        ap.error(f"--size must be WIDTHxHEIGHT, got {args.size!r}")
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        ap.error(f"--size must be 16..4096 pixels each way, got {args.size!r}")
    cv2.setNumThreads(1)
    threadpool_limits(1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_kitti(tmp / "kitti", frames=args.frames, seed=args.seed)
        options = KittiPrepOptions()
        source = kitti_source(tmp / "kitti", kitti_frames(tmp / "kitti", date="2011_09_26", drive="1"), options)
        maker = options.sample_maker()
        kitti = captured_renders([lambda i=i: maker(source.frame(i), Timings()) for i in range(len(source))])
        bag = synth_bag(tmp / "bag", ("ros1",), seconds=args.bag_seconds, seed=args.seed, size=(w, h))["ros1"]
        topics = BagTopics("/camera/color/image_raw", "/scan", depth="/camera/depth/image_rect_raw", imu="/imu/data")
        bag_options = BagOptions(topics, floor_frame="base_link")
        frames = BagFrameSource([index_bag(bag, bag_options)])
        bag_maker = BagPrepOptions(bag_options, sizes=((64, 48),)).sample_maker()
        robot = captured_renders([lambda i=i: bag_maker(frames.frame(i), Timings()) for i in range(len(frames))])
    print(f"one thread, CPU time, median of {args.repeats} alternating repeats")
    measure("KITTI 1242x375", kitti, args.repeats)
    measure(f"bag {w}x{h} + 64x48", robot, args.repeats)


if __name__ == "__main__":
    main()
