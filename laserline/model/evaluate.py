"""Evaluate a checkpoint on records: predict, upsample to the ground truth, refine, score."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import LaserlineError
from ..evaluation.metrics import KITTI_PROTOCOL, METRIC_NAMES, NYU_PROTOCOL, EvalProtocol, image_metrics, mean_metrics
from ..records import RecordSet
from .data import RecordsDataset
from .train import load_checkpoint

__all__ = ["evaluate_sweep", "evaluate_checkpoint", "check_records_match", "median_refine", "format_table", "predict_records"]


def median_refine(depth: torch.Tensor, size: int = 5) -> torch.Tensor:
    """The paper's refinement: a size x size median filter on the predicted depth (B,1,H,W)."""
    pad = size // 2
    x = F.pad(depth, (pad, pad, pad, pad), mode="replicate")
    patches = x.unfold(2, size, 1).unfold(3, size, 1)
    return patches.reshape(*patches.shape[:4], -1).median(dim=-1).values


def predict_depth(net, item: dict, shape: tuple[int, int], refine: bool, device: str) -> np.ndarray:
    """One sample's depth (H, W) metres at the ground truth's resolution: the network's half-
    resolution prediction, bilinearly upsampled, then (optionally) median-refined."""
    ref = item["reference"][None].to(device)
    logits = net(item["rgb"][None].to(device), ref if net.config.use_reference else None)
    ref_half = F.interpolate(ref, size=logits.shape[-2:], mode="bilinear", align_corners=False)
    depth = F.interpolate(net.depth(logits, ref_half), size=shape, mode="bilinear", align_corners=False)
    if refine:
        depth = median_refine(depth)
    return depth[0, 0].cpu().numpy()


def check_records_match(meta: dict, records: RecordSet, allow_other_laser: bool = False) -> None:
    """Refuse records the checkpoint was not made for, saying what differs."""
    expect = meta.get("records_expect", {})
    m = records.manifest
    problems = []
    if expect.get("dataset") and m.get("dataset") != expect["dataset"]:
        problems.append(f"dataset {m.get('dataset')!r}, the checkpoint was trained on {expect['dataset']!r}")
    size = expect.get("size")
    if size and size not in (m.get("sizes") or []):
        problems.append(f"no {size} copies (has {m.get('sizes') or 'none'}); prepare them with --size {size}")
    if not allow_other_laser and expect.get("laser_height_m") is not None and m.get("laser_height_m") != expect["laser_height_m"]:
        problems.append(f"laser at {m.get('laser_height_m')} m, the checkpoint's at {expect['laser_height_m']} m")
    if problems:
        raise LaserlineError(f"{records.directory}: does not match the checkpoint: " + "; ".join(problems))


def evaluate_checkpoint(checkpoint: str | Path, records: str | Path, refine: bool = True,
                        protocol: EvalProtocol | None = None, device: str = "cpu",
                        allow_other_laser: bool = False) -> dict:
    """Per-image metrics then their mean, at the ground truth's full resolution."""
    net, meta = load_checkpoint(checkpoint, device)
    rs = RecordSet(records, verify=True)
    check_records_match(meta, rs, allow_other_laser)
    if protocol is None:
        protocol = KITTI_PROTOCOL if rs.manifest.get("dataset") == "kitti-raw" else NYU_PROTOCOL
    size = meta.get("records_expect", {}).get("size")
    data = RecordsDataset([records], size, None, verify=False)
    per_image = []
    with torch.no_grad():
        for i in range(len(data)):
            gt = rs.sample(i, ["depth"])["depth"].astype(np.float64)
            pred = predict_depth(net, data[i], gt.shape, refine, device)
            per_image.append(image_metrics(pred, gt, protocol))
    result = mean_metrics(per_image)
    result["protocol"] = protocol.describe()
    result["refine"] = refine
    return result


def evaluate_sweep(checkpoints: list[str | Path], sweep_dir: str | Path, refine: bool = True, device: str = "cpu") -> list[dict]:
    """Metrics of each checkpoint in every height band of a sweep set: rows for CSV and plot."""
    from ..evaluation.sweep import read_sweep

    rs, spec = read_sweep(sweep_dir)
    protocol = KITTI_PROTOCOL if rs.manifest.get("dataset") == "kitti-raw" else NYU_PROTOCOL
    rows = []
    for ck in checkpoints:
        net, meta = load_checkpoint(ck, device)
        check_records_match(meta, rs, allow_other_laser=True)
        data = RecordsDataset([rs.directory], meta.get("records_expect", {}).get("size"), None, verify=False)
        per_height: dict[float, list] = {h: [] for h in spec["heights_m"]}
        pixels = {h: 0 for h in spec["heights_m"]}
        with torch.no_grad():
            for i in range(len(data)):
                s = rs.sample(i, ["depth", "height_above_floor_m"])
                gt = s["depth"].astype(np.float64)
                pred = predict_depth(net, data[i], gt.shape, refine, device)
                hmap = s["height_above_floor_m"]
                scored = protocol.mask(*gt.shape) & (gt > protocol.min_depth_m) & (gt < protocol.max_depth_m)
                for h in spec["heights_m"]:
                    band = np.abs(hmap - h) <= spec["band_half_width_m"]
                    pixels[h] += int((band & scored).sum())  # the pixels actually scored
                    per_height[h].append(image_metrics(pred, gt, protocol, valid=band))
        for h in spec["heights_m"]:
            valid_rows = [r for r in per_height[h] if r is not None]
            m = mean_metrics(valid_rows) if valid_rows else {n: float("nan") for n in METRIC_NAMES}
            rows.append({"model": Path(ck).parent.name, "height_m": h, "pixels": pixels[h], **{n: m[n] for n in METRIC_NAMES}})
    return rows


def format_table(rows: dict[str, dict]) -> str:
    """The paper's Table I layout: one row per model."""
    head = f"{'model':<28}" + "".join(f"{n:>9}" for n in METRIC_NAMES)
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(f"{name:<28}" + "".join(f"{r[n]:>9.3f}" for n in METRIC_NAMES))
    return "\n".join(lines)


def predict_records(checkpoint: str | Path, records: str | Path, out: str | Path, refine: bool = True,
                    device: str = "cpu", limit: int | None = None) -> list[Path]:
    """Predicted depth of every sample at its full resolution as 16-bit PNG (millimetres) and a
    colour visualisation; returns the PNG paths."""
    import cv2

    from ..viz.previews import colorize_depth

    net, meta = load_checkpoint(checkpoint, device)
    rs = RecordSet(records)
    check_records_match(meta, rs, allow_other_laser=True)
    size = meta.get("records_expect", {}).get("size")
    data = RecordsDataset([records], size, None, verify=False)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with torch.no_grad():
        for i in range(len(data) if limit is None else min(limit, len(data))):
            s = rs.sample(i, ["frame_id", "depth"])
            d = predict_depth(net, data[i], s["depth"].shape, refine, device)
            name = str(s["frame_id"]).replace("/", "_")
            p = out / f"{name}.png"
            cv2.imwrite(str(p), np.clip(np.round(d * 1000.0), 0, 65535).astype(np.uint16))
            cv2.imwrite(str(out / f"{name}_colour.png"), colorize_depth(d, float(np.percentile(d, 99)))[..., ::-1])
            paths.append(p)
    return paths
