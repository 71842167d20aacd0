"""What is left to speed up: cProfile, on the CPU clock, of today's one-worker prep of synthetic NYU
and KITTI street frames, the functions of most own time each (no baseline: a profile, not a ratio).

    python benchmarks/profile_prep.py [--frames 32] [--top 16]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
from threadpoolctl import threadpool_limits

from laserline.sources.kitti.prep import KittiPrepOptions, kitti_frames, prep_kitti
from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu
from laserline.synth.nyu import synth_nyu
from laserline.synth.streets import synth_kitti


def profile(name: str, frames: int, top: int, call: Callable[[], object]) -> None:
    """Run ``call`` under cProfile with the CPU clock; print its ``top`` functions by own time."""
    pr = cProfile.Profile(time.process_time)
    pr.enable()
    call()
    pr.disable()
    print(f"===== {name}: {frames} frames, tottime = CPU seconds")
    pstats.Stats(pr).sort_stats("tottime").print_stats(top)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--top", type=int, default=16, help="functions printed per source")
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one core, as one prep worker
    threadpool_limits(1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_nyu(tmp / "nyu", frames=args.frames, seed=0)
        synth_kitti(tmp / "kitti", frames=args.frames, seed=0)
        frames = kitti_frames(tmp / "kitti", date="2011_09_26", drive="1")
        mat = tmp / "nyu" / "nyu_depth_v2_labeled.mat"
        profile(
            "NYU",
            args.frames,
            args.top,
            lambda: prep_nyu(mat, tmp / "n", NyuPrepOptions(shard_size=16), workers=1, progress=False),
        )
        profile(
            "KITTI",
            args.frames,
            args.top,
            lambda: prep_kitti(
                tmp / "kitti", tmp / "k", frames, KittiPrepOptions(shard_size=16), workers=1, progress=False
            ),
        )


if __name__ == "__main__":
    main()
