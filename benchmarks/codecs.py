"""What each shard codec costs and saves, per column: write ms, read ms and kB per sample.

    python benchmarks/codecs.py [--frames 8]

Prepares synthetic NYU frames (640x480, with a 320x256 resized copy) and KITTI street frames
(1242x375), reads their columns back, and writes each column alone, one sample per chunk as the
shard writer does, with each codec into an in-memory HDF5 file (best of 3, one core), then reads
it back sample by sample (CPU time: the machine may be shared). Codecs: none, deflate (gzip) levels
1 and 4, lzf (not reproducible:
see records/writer.py), and hdf5plugin's Zstandard, LZ4, Blosc (lz4 / zstd, byte shuffle) and
Blosc2, each with and without HDF5's byte shuffle where that applies. The columns' chosen codecs
are records.writer.CODECS / records.schema.Column.codec_name.
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

import h5py
import hdf5plugin
import numpy as np

from laserline.geometry.camera import Size
from laserline.records.writer import codec_of
from laserline.sources.kitti.prep import KittiPrepOptions, kitti_frames, prep_kitti
from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu
from laserline.synth.nyu import synth_nyu
from laserline.synth.streets import synth_kitti

CODECS = {
    "none": {},
    "gzip1": dict(compression="gzip", compression_opts=1),
    "gzip1+shuffle": dict(compression="gzip", compression_opts=1, shuffle=True),
    "gzip4+shuffle": dict(compression="gzip", compression_opts=4, shuffle=True),
    "lzf+shuffle": dict(compression="lzf", shuffle=True),
    "zstd1": dict(hdf5plugin.Zstd(clevel=1)),
    "zstd1+shuffle": dict(**hdf5plugin.Zstd(clevel=1), shuffle=True),
    "zstd3+shuffle": dict(**hdf5plugin.Zstd(clevel=3), shuffle=True),
    "lz4+shuffle": dict(**hdf5plugin.LZ4(), shuffle=True),
    "blosc-lz4-shuffle": dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)),
    "blosc-zstd1-shuffle": dict(hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.SHUFFLE)),
    "blosc2-lz4-shuffle": dict(hdf5plugin.Blosc2(cname="lz4", clevel=5, filters=hdf5plugin.Blosc2.SHUFFLE)),
}


def one(a: np.ndarray, kw: dict) -> tuple[float, float, int]:
    """(write s, read s, bytes) of a (N, ...) array, one sample per chunk."""
    buf = io.BytesIO()
    t0 = time.process_time()
    with h5py.File(buf, "w", libver=("earliest", "v110"), fs_strategy="none") as f:
        f.create_dataset("x", data=a, chunks=(1,) + a.shape[1:], track_times=False, **kw)
    t1 = time.process_time()
    with h5py.File(buf, "r") as f:
        ds = f["x"]
        for i in range(len(a)):
            ds[i]
    return t1 - t0, time.process_time() - t1, len(buf.getvalue())


def columns(shard: Path, names: list[str]) -> dict[str, np.ndarray]:
    with h5py.File(shard, "r") as f:
        return {k: f[k][()] for k in names if k in f}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=8)
    args = ap.parse_args()
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    threadpool_limits(1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_nyu(tmp / "nyu", frames=args.frames, seed=0)
        prep_nyu(
            tmp / "nyu" / "nyu_depth_v2_labeled.mat",
            tmp / "nyu-rec",
            NyuPrepOptions(shard_size=args.frames, sizes=(Size(320, 256),)),
            progress=False,
        )
        synth_kitti(tmp / "kitti", frames=args.frames, seed=0)
        prep_kitti(
            tmp / "kitti",
            tmp / "kitti-rec",
            kitti_frames(tmp / "kitti", date="2011_09_26", drive="1"),
            KittiPrepOptions(shard_size=args.frames),
            progress=False,
        )
        sets = {
            "NYU": columns(
                tmp / "nyu-rec" / "shard-00000.h5",
                [
                    "rgb",
                    "depth",
                    "raw_depth",
                    "reference",
                    "rgb_320x256",
                    "depth_320x256",
                    "raw_depth_320x256",
                    "reference_320x256",
                ],
            ),
            "KITTI": columns(
                tmp / "kitti-rec" / "shard-00000.h5", ["rgb", "depth", "raw_depth", "reference", "laser_pixels"]
            ),
        }
    print(f"per sample, best of 3, CPU time of one core: write ms / read ms / kB ({args.frames} samples a column)")
    for dataset, cols in sets.items():
        for name, a in cols.items():
            n = len(a)
            print(f"{dataset} {name} {a.dtype} {a.shape[1:]}: raw {a[0].nbytes / 1e3:.0f} kB; chosen: {codec_of(name)}")
            for cname, kw in CODECS.items():
                if "shuffle" in cname and a.dtype.itemsize == 1 and "blosc" not in cname and cname != "gzip1+shuffle":
                    continue  # a byte shuffle of one-byte values changes nothing
                runs = [one(a, kw) for _ in range(3)]
                w, r, size = min(x[0] for x in runs), min(x[1] for x in runs), runs[0][2]
                print(f"    {cname:20s} {1000 * w / n:6.2f} {1000 * r / n:6.2f} {size / n / 1e3:8.1f}")


if __name__ == "__main__":
    main()
