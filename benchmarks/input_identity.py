"""What it costs to know a job's inputs (records/inputs.py) and a checkpoint's contents (model/train.py).

    python benchmarks/input_identity.py [--mb 1024] [--config paper]

(1) A file of ``--mb`` MiB (a stand-in for NYU's 2.8 GB labeled .mat) identified by its full
sha256 the first time (read and hashed; the file was just written, so it comes from the page
cache: the hashing, not the disk), and again as a resume would find it (the stat unchanged, more
than RACY_S after the hashing): bytes read and wall time of each; baseline, in the same run,
reading the file without hashing. (2) A ``--config`` network's checkpoint (weights, buffers and
Adam's state after one step) hashed whole (checkpoint_sha256) and checked for non-finite values,
against torch.save of the same checkpoint to memory.
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
from pathlib import Path

from laserline.records.inputs import RACY_S, identify_inputs, write_listing


def _read_all(path: Path) -> None:
    with open(path, "rb") as fh:
        while fh.read(1 << 20):
            pass


def inputs(mb: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "labeled.mat"
        with open(big, "wb") as fh:
            block = os.urandom(1 << 20)
            for _ in range(mb):
                fh.write(block)
        time.sleep(RACY_S + 0.1)  # as a resume finds it: hashed well after the file last changed
        t0 = time.perf_counter()
        _read_all(big)
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        first = identify_inputs({"mat": big}, workers=1)
        first_s = time.perf_counter() - t0
        write_listing(tmp, first)
        t0 = time.perf_counter()
        again = identify_inputs({"mat": big}, tmp)
        again_s = time.perf_counter() - t0
        print(
            f"inputs: {mb} MiB file; reading it alone {read_s:.2f} s ({mb / read_s:.0f} MiB/s); first run: "
            f"{first.hashed_bytes / 2**20:.0f} MiB hashed in {first_s:.2f} s ({mb / first_s:.0f} MiB/s, "
            f"{first_s / read_s:.1f}x the read); resume: {again.hashed_bytes} bytes read, {1000 * again_s:.2f} ms"
        )


def checkpoint(config_name: str) -> None:
    import torch

    from laserline.model.checkpoint import checkpoint_sha256, non_finite_tensors
    from laserline.model.network import LaserlineNet
    from laserline.model.train import CONFIGS

    cfg = CONFIGS[config_name]
    net = LaserlineNet(cfg.net)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    w, h = (int(v) for v in (cfg.size or "320x256").split("x"))
    logits = net(torch.rand(1, 3, h, w), torch.rand(1, 1, h, w) if cfg.net.use_reference else None)
    logits.mean().backward()
    opt.step()
    ck = {"model": net.state_dict(), "optimizer": opt.state_dict(), "iteration": 1}
    n_bytes = sum(t.numel() * t.element_size() for t in net.state_dict().values())
    t0 = time.perf_counter()
    torch.save(ck, io.BytesIO())
    save_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    checkpoint_sha256(ck)
    hash_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    non_finite_tensors(ck)
    finite_s = time.perf_counter() - t0
    print(
        f"checkpoint ({config_name}: {n_bytes / 1e6:.0f} MB of weights and buffers, Adam's moments beside): "
        f"torch.save to memory {save_s:.2f} s; checkpoint_sha256 {hash_s:.2f} s; finiteness check {finite_s:.2f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mb", type=int, default=1024, help="file size in MiB")
    ap.add_argument("--config", default="paper", choices=["paper", "small", "tiny"])
    args = ap.parse_args()
    inputs(args.mb)
    checkpoint(args.config)


if __name__ == "__main__":
    main()
