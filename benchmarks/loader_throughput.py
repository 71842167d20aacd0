"""Loader throughput: samples/s the training loader delivers from shards (HDF5 decode, the paper's
augmentation, collation), at the tiny, small and paper configs' sizes and batches, with 0..8 workers,
against the rate a GPU trains at.

    python benchmarks/loader_throughput.py [--frames 32] [--workers 0 1 2 4 8] [--batches 12]
        [--gpu-samples-per-s R]

The loader is the one `laserline train` uses (laserline.model.train.training_loader: one DataLoader
for the run, RankBatches, workers with their own HDF5 handles, read-ahead). Records: synthetic
NYU frames (640x480) prepared with 64x48 and 320x256 copies. Each line: samples/s in steady state
(the first batch, which pays the workers' start, timed apart as "start"; the batches the workers read
ahead meanwhile are left out of the rate).

The GPU rate: give --gpu-samples-per-s (measured with benchmarks/train_throughput.py on the card);
without it the paper's figure is used: 80 k frames in 33 h is 0.67 samples/s an epoch, so the
printout gives the epochs in 33 h that the loader could feed (loader rate / 0.67).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

import torch

from laserline.model.data import Augmentation, RecordsDataset
from laserline.model.distributed import DistEnv
from laserline.model.train import CONFIGS, training_loader
from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu
from laserline.synth.nyu import synth_nyu

PAPER_FRAMES, PAPER_HOURS = 80_000, 33.0  # Liao et al. 2017: 80 k training frames, 33 hours on one GPU
PAPER_RATE_PER_EPOCH = PAPER_FRAMES / (PAPER_HOURS * 3600.0)  # samples/s for one epoch in 33 h


def measure(records: Path, config: str, workers: int, batches: int) -> tuple[float, float]:
    """(seconds to the first batch, samples/s over ``batches`` after the ones read ahead while the
    first was made: 4 a worker) for one config's loader."""
    cfg = CONFIGS[config]
    data = RecordsDataset([records], cfg.size, Augmentation(), verify=False)
    batch = min(cfg.batch, len(data))
    skip = max(1, 4 * workers)
    loader = training_loader(
        data, batch, 0, 0, skip + batches, DistEnv(), workers, pin_memory=torch.cuda.is_available()
    )
    t0 = time.perf_counter()
    it = iter(loader)
    next(it)
    start_s = time.perf_counter() - t0
    for _ in range(skip - 1):
        next(it)
    t1 = time.perf_counter()
    n = sum(len(b["rgb"]) for b in it)
    return start_s, n / (time.perf_counter() - t1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2, 4, 8])
    ap.add_argument("--batches", type=int, default=12)
    ap.add_argument("--configs", nargs="+", default=["tiny", "small", "paper"])
    ap.add_argument("--gpu-samples-per-s", type=float, default=None)
    args = ap.parse_args()
    warnings.filterwarnings("ignore", message="This DataLoader will create")  # more workers than CPUs: on purpose
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synth_nyu(tmp / "data", frames=args.frames, seed=0)
        sizes = tuple(sorted({tuple(int(x) for x in CONFIGS[c].size.split("x")) for c in args.configs}))
        prep_nyu(tmp / "data" / "nyu_depth_v2_labeled.mat", tmp / "rec", NyuPrepOptions(sizes=sizes), progress=False)
        print(f"{os.cpu_count()} CPU(s), torch {torch.__version__}, {args.frames} records, augmentation on")
        if args.gpu_samples_per_s:
            print(f"GPU rate: {args.gpu_samples_per_s:.1f} samples/s (given, --gpu-samples-per-s)")
        else:
            print(
                f"GPU rate: no GPU measured here; the paper's {PAPER_FRAMES} frames in {PAPER_HOURS:g} h = "
                f"{PAPER_RATE_PER_EPOCH:.2f} samples/s per epoch trained in that time"
            )
        for name in args.configs:
            cfg = CONFIGS[name]
            for w in args.workers:
                start_s, rate = measure(tmp / "rec", name, w, args.batches)
                if args.gpu_samples_per_s:
                    vs = f"{rate / args.gpu_samples_per_s:.2f}x the GPU's rate"
                else:
                    vs = f"feeds {rate / PAPER_RATE_PER_EPOCH:.0f} epochs of 80 k in 33 h"
                print(
                    f"{name:<6} {cfg.size:>8} batch {cfg.batch:>2}  workers {w}: {rate:8.1f} samples/s "
                    f"(start {start_s:.2f} s)  {vs}"
                )


if __name__ == "__main__":
    main()
