"""Evaluate a checkpoint on records: predict, upsample to the ground truth, refine, score."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..errors import LaserlineError
from ..evaluation.metrics import KITTI_PROTOCOL, METRIC_NAMES, NYU_PROTOCOL, EvalProtocol, image_metrics, mean_metrics
from ..records import RecordSet
from .data import RecordsDataset
from .predict import predict_depth
from .train import check_records_match, load_checkpoint

__all__ = ["evaluate_sweep", "evaluate_checkpoint", "format_table"]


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
    """Metrics of each checkpoint at every height of a sweep set: rows for CSV and plot.

    Set "band": the pixels whose ground truth lies within the band at each height, the records'
    own laser. Set "mounted" (sweeps made with mount_laser): the whole image, with the reference
    from the laser mounted at each height; frames whose laser there sees nothing are left out."""
    from ..evaluation.sweep import read_sweep

    rs, spec = read_sweep(sweep_dir)
    protocol = KITTI_PROTOCOL if rs.manifest.get("dataset") == "kitti-raw" else NYU_PROTOCOL
    heights = spec["heights_m"]
    rows = []
    for ck in checkpoints:
        net, meta = load_checkpoint(ck, device)
        check_records_match(meta, rs, allow_other_laser=True)
        size = meta.get("records_expect", {}).get("size")
        mounted_key = "mounted_reference" + (f"_{size}" if size else "")
        if spec.get("mounted") and mounted_key not in rs.keys():
            raise LaserlineError(f"{sweep_dir}: no mounted references at {size or 'full resolution'} for {ck}")
        data = RecordsDataset([rs.directory], size, None, verify=False)
        per: dict[tuple[str, float], list] = {(kind, h): [] for kind in ("band", "mounted") for h in heights}
        pixels = {key: 0 for key in per}
        with torch.no_grad():
            for i in range(len(data)):
                keys = ["depth", "height_above_floor_m"] + ([mounted_key, "mounted_laser_valid"] if spec.get("mounted") else [])
                s = rs.sample(i, keys)
                gt = s["depth"].astype(np.float64)
                item = data[i]
                pred = predict_depth(net, item, gt.shape, refine, device)
                hmap = s["height_above_floor_m"]
                scored = protocol.mask(*gt.shape) & (gt > protocol.min_depth_m) & (gt < protocol.max_depth_m)
                for k, h in enumerate(heights):
                    band = np.abs(hmap - h) <= spec["band_half_width_m"]
                    pixels["band", h] += int((band & scored).sum())  # the pixels actually scored
                    per["band", h].append(image_metrics(pred, gt, protocol, valid=band))
                    if spec.get("mounted") and s["mounted_laser_valid"][k]:
                        mounted = {**item, "reference": torch.from_numpy(np.ascontiguousarray(s[mounted_key][k]))[None]}
                        pixels["mounted", h] += int(scored.sum())
                        per["mounted", h].append(image_metrics(predict_depth(net, mounted, gt.shape, refine, device), gt, protocol))
        for kind in ("band", "mounted") if spec.get("mounted") else ("band",):
            for h in heights:
                valid_rows = [r for r in per[kind, h] if r is not None]
                m = mean_metrics(valid_rows) if valid_rows else {n: float("nan") for n in METRIC_NAMES}
                rows.append({"model": Path(ck).parent.name, "set": kind, "height_m": h, "pixels": pixels[kind, h],
                             **{n: m[n] for n in METRIC_NAMES}})
    return rows


def format_table(rows: dict[str, dict]) -> str:
    """The paper's Table I layout: one row per model."""
    head = f"{'model':<28}" + "".join(f"{n:>9}" for n in METRIC_NAMES)
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(f"{name:<28}" + "".join(f"{r[n]:>9.3f}" for n in METRIC_NAMES))
    return "\n".join(lines)
