"""Training: configs, the loop, checkpoints with everything needed to resume and to predict."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from ..records import RecordSet
from .data import IMAGENET_MEAN, IMAGENET_STD, Augmentation, RecordsDataset
from .losses import laserline_loss
from .network import LaserlineNet, NetConfig

__all__ = ["TrainConfig", "CONFIGS", "train", "load_checkpoint"]


@dataclass(frozen=True)
class TrainConfig:
    net: NetConfig
    size: str | None  # records' resized copies to train on ("320x256") or None (full resolution)
    batch: int
    lr: float
    augment: bool = True
    alpha: float = 1.0
    classification: bool = True
    regression: bool = True


CONFIGS = {
    # the paper: ResNet-50, 320x256 input, batch 16
    "paper": TrainConfig(NetConfig(depth=50), "320x256", 16, 1e-4),
    "small": TrainConfig(NetConfig(depth=18, decoder_channels=(128, 64, 32, 32)), "320x256", 8, 2e-4),
    # minutes on 2 CPU cores
    "tiny": TrainConfig(NetConfig(depth=18, decoder_channels=(64, 32, 16, 16)), "64x48", 4, 3e-3, augment=False),
}


def _expectations(directories, size: str | None) -> dict:
    """What evaluation records must match: the dataset, the laser height and the input size."""
    m = RecordSet(directories[0]).manifest
    return {"dataset": m.get("dataset"), "laser_height_m": m.get("laser_height_m"), "size": size}


def _records_hashes(directories) -> list[str]:
    return [RecordSet(d).manifest.hash for d in directories]


def train(records: list[str], out: str | Path, config: TrainConfig, iters: int, device: str = "cpu",
          resume: str | Path | None = None, progress: bool = True, log_every: int = 10, seed: int = 0) -> Path:
    """Train for ``iters`` iterations; writes ``out/checkpoint.pt`` and ``out/log.jsonl``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    data = RecordsDataset(records, config.size, Augmentation() if config.augment else None, seed)
    if len(data) == 0:
        raise ValueError(f"no samples in {records}")
    start = 0
    if resume is not None:
        ck = torch.load(resume, map_location="cpu", weights_only=False)
        net_config = NetConfig(**{**ck["net_config"], "decoder_channels": tuple(ck["net_config"]["decoder_channels"])})
        start = ck["iteration"]
    else:
        lo, hi = data.residual_range() if config.net.global_skip else (0.0, 10.0)
        net_config = replace(config.net, bin_min=lo, bin_max=hi)
    net = LaserlineNet(net_config).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    if resume is not None:
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
    loader = DataLoader(data, batch_size=min(config.batch, len(data)), shuffle=True, drop_last=True,
                        generator=torch.Generator().manual_seed(seed + start))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=iters, initial=start, desc="train", unit="it")
    log = open(out / "log.jsonl", "a")
    it, t0 = start, time.perf_counter()
    net.train()
    while it < iters:
        data.epoch += 1
        for batch in loader:
            if it >= iters:
                break
            rgb, ref, depth, valid = (batch[k].to(device) for k in ("rgb", "reference", "depth", "valid"))
            logits = net(rgb, ref if net_config.use_reference else None)
            half = logits.shape[-2:]
            depth_h = torch.nn.functional.interpolate(depth, size=half, mode="nearest")
            valid_h = torch.nn.functional.interpolate(valid.float(), size=half, mode="nearest") > 0.5
            ref_h = torch.nn.functional.interpolate(ref, size=half, mode="bilinear", align_corners=False)
            target = depth_h - ref_h if net_config.global_skip else depth_h
            losses = laserline_loss(logits, target, valid_h, net.centres, config.alpha, config.classification, config.regression)
            opt.zero_grad()
            losses["loss"].backward()
            opt.step()
            it += 1
            if it % log_every == 0 or it == iters:
                row = {"iteration": it, **{k: v.item() for k, v in losses.items()}, "seconds": time.perf_counter() - t0}
                log.write(json.dumps(row) + "\n")
                log.flush()
            if bar:
                bar.update(1)
                bar.set_postfix(loss=f"{losses['loss'].item():.3f}")
    if bar:
        bar.close()
    log.close()
    path = out / "checkpoint.pt"
    torch.save({
        "model": net.state_dict(), "optimizer": opt.state_dict(), "iteration": it,
        "net_config": asdict(net_config), "train_config": {**asdict(config), "net": asdict(config.net)},
        "normalisation": {"mean": IMAGENET_MEAN.tolist(), "std": IMAGENET_STD.tolist()},
        "records": [str(r) for r in records], "records_manifest_hash": _records_hashes(records),
        "records_expect": _expectations(records, config.size),
    }, path)
    return path


def load_checkpoint(path: str | Path, device: str = "cpu") -> tuple[LaserlineNet, dict]:
    """The network (eval mode) and the checkpoint's metadata."""
    ck = torch.load(path, map_location=device, weights_only=False)
    cfg = dict(ck["net_config"])
    cfg["decoder_channels"] = tuple(cfg["decoder_channels"])
    net = LaserlineNet(NetConfig(**cfg)).to(device)
    net.load_state_dict(ck["model"])
    return net.eval(), ck
