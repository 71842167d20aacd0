"""One prep run of one tree, in its own process: run by benchmarks/prep_nyu.py and prep_kitti.py.

    python benchmarks/_prep_child.py ROOT JOB DATA OUT CLOCK WORKERS SHARD_SIZE

ROOT's laserline goes first on sys.path (an older commit's worktree, or today's tree), with one
thread (OpenCV and BLAS). JOB is one of
- nyu: prep-nyu of DATA/nyu/nyu_depth_v2_labeled.mat (one laser at 0.8 m);
- kitti: prep-kitti of DATA/kitti, drive 2011_09_26 0001;
- io-nyu, io-kitti: the I/O alone, today's layout only: every frame read and shards of rgb and three
  image-sized float maps written by prep's writer, no geometry.
Prep goes through the tree's own Python API (laserline.sources.<name>.prep, or laserline.prep.<name>
in trees before issue 20). CLOCK "cpu" counts this process's CPU time (see _compare.clock). Prints
one JSON line: {"stages": PrepSummary.timings_s, "total_s": PrepSummary.wall_s, "samples": written}
for prep, {"io_s": seconds} for the I/O alone.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from _compare import clock

DRIVE = ("2011_09_26", "1")


def prep(job: str, data: Path, out: Path, workers: int, shard_size: int) -> dict:
    """Prep of ``job`` ("nyu" or "kitti") through the tree's API; the summary's timings."""
    if job == "nyu":
        try:  # the layout of issue 20 (one folder per source)
            from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu
        except ImportError:  # trees before it
            from laserline.prep.nyu import NyuPrepOptions, prep_nyu
        s = prep_nyu(
            data / "nyu" / "nyu_depth_v2_labeled.mat",
            out,
            NyuPrepOptions(shard_size=shard_size),
            workers=workers,
            progress=False,
        )
    else:
        try:
            from laserline.sources.kitti.prep import KittiPrepOptions, kitti_frames, prep_kitti
        except ImportError:
            from laserline.prep.kitti import KittiPrepOptions, kitti_frames, prep_kitti
        frames = kitti_frames(data / "kitti", date=DRIVE[0], drive=DRIVE[1])
        s = prep_kitti(
            data / "kitti", out, frames, KittiPrepOptions(shard_size=shard_size), workers=workers, progress=False
        )
    return {"stages": dict(s.timings_s), "total_s": s.wall_s, "samples": s.samples_written}


def io_only(job: str, data: Path, out: Path, shard_size: int) -> float:
    """Seconds to read every frame and write shards of rgb + three image-sized float maps (today's tree)."""
    import numpy as np

    from laserline.records.schema import SampleStack
    from laserline.records.writer import write_shard

    def stack(arrays: list[np.ndarray]) -> SampleStack:  # as prep hands them to the writer: no stacked copies
        return SampleStack(arrays, arrays[0].dtype, arrays[0].shape)

    out.mkdir(parents=True)
    if job == "io-nyu":
        from laserline.sources.nyu.reader import NyuLabeled

        reader = NyuLabeled(data / "nyu" / "nyu_depth_v2_labeled.mat")
        t0 = time.perf_counter()
        for k, start in enumerate(range(0, len(reader), shard_size)):
            fs = [reader.frame(i) for i in range(start, min(len(reader), start + shard_size))]
            write_shard(
                out / f"shard-{k:05d}.h5",
                {
                    "rgb": stack([f.rgb for f in fs]),
                    "depth": stack([f.depth_m for f in fs]),
                    "raw_depth": stack([f.raw_depth_m for f in fs]),
                    "reference": stack([f.depth_m for f in fs]),
                },
            )
        return time.perf_counter() - t0
    from laserline.sources.kitti.prep import kitti_frames
    from laserline.sources.kitti.reader import KittiDrive

    frames = [f for _, _, f in kitti_frames(data / "kitti", date=DRIVE[0], drive=DRIVE[1])]
    drive = KittiDrive(data / "kitti", DRIVE[0], "0001")
    t0 = time.perf_counter()
    for k in range(0, len(frames), shard_size):
        fs = frames[k : k + shard_size]
        rgb = stack([drive.image(f) for f in fs])
        velo = [drive.velo(f) for f in fs]
        z = np.zeros((len(fs),) + rgb.shape[1:3], np.float32)
        write_shard(out / f"shard-{k:05d}.h5", {"rgb": rgb, "depth": z, "raw_depth": z, "reference": z + len(velo)})
    return time.perf_counter() - t0


def main() -> None:
    if len(sys.argv) != 8 or sys.argv[2] not in ("nyu", "kitti", "io-nyu", "io-kitti"):
        print(__doc__)
        sys.exit(0 if sys.argv[1:] in (["-h"], ["--help"]) else 2)
    root, job, data, out = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4])
    clock_kind, workers, shard_size = sys.argv[5], int(sys.argv[6]), int(sys.argv[7])
    sys.path.insert(0, str(root))
    import cv2
    from threadpoolctl import threadpool_limits

    import laserline

    assert Path(laserline.__file__).resolve().is_relative_to(root.resolve()), laserline.__file__
    cv2.setNumThreads(1)  # one core, as one prep worker
    threadpool_limits(1)
    with clock(clock_kind):
        res = (
            {"io_s": io_only(job, data, out, shard_size)}
            if job.startswith("io-")
            else prep(job, data, out, workers, shard_size)
        )
    print(json.dumps(res))


if __name__ == "__main__":
    main()
