"""Evaluate a checkpoint on records: predict, upsample to the ground truth, refine, score."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..errors import LaserlineError
from ..evaluation.metrics import METRIC_NAMES, EvalProtocol, image_metrics, mean_metrics, protocol_for
from ..geometry.camera import Size
from ..records import RecordSet
from ..records.schema import column_name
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
        protocol = protocol_for(rs.manifest.get("dataset"))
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
    """Metrics of each checkpoint at every height of a sweep set (evaluation.sweep.SweepScores):
    rows for CSV and plot, the "band" set and, for sweeps made with mount_laser, the "mounted" set."""
    from ..evaluation.sweep import SWEEP_SETS, SweepScores, read_sweep

    rs, spec = read_sweep(sweep_dir)
    protocol = protocol_for(rs.manifest.get("dataset"))
    mounted = bool(spec.get("mounted"))
    rows = []
    for ck in checkpoints:
        net, meta = load_checkpoint(ck, device)
        check_records_match(meta, rs, allow_other_laser=True)
        size = meta.get("records_expect", {}).get("size")
        mounted_key = column_name("mounted_reference", Size.parse(size) if size else None)
        if mounted and mounted_key not in rs.keys():
            raise LaserlineError(f"{sweep_dir}: no mounted references at {size or 'full resolution'} for {ck}")
        data = RecordsDataset([rs.directory], size, None, verify=False)
        scores = SweepScores(spec["heights_m"], spec["band_half_width_m"], protocol)
        keys = ["depth", "height_above_floor_m"] + ([mounted_key, "mounted_laser_valid"] if mounted else [])
        with torch.no_grad():
            for i in range(len(data)):
                s = rs.sample(i, keys)
                gt = s["depth"].astype(np.float64)
                item = data[i]
                scores.add_band(predict_depth(net, item, gt.shape, refine, device), gt, s["height_above_floor_m"])
                for k in np.flatnonzero(s["mounted_laser_valid"]) if mounted else ():
                    with_mounted = {**item, "reference": torch.from_numpy(np.ascontiguousarray(s[mounted_key][k]))[None]}
                    scores.add_mounted(int(k), predict_depth(net, with_mounted, gt.shape, refine, device), gt)
        rows += scores.rows(Path(ck).parent.name, SWEEP_SETS if mounted else ("band",))
    return rows


def format_table(rows: dict[str, dict]) -> str:
    """The paper's Table I layout: one row per model."""
    head = f"{'model':<28}" + "".join(f"{n:>9}" for n in METRIC_NAMES)
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(f"{name:<28}" + "".join(f"{r[n]:>9.3f}" for n in METRIC_NAMES))
    return "\n".join(lines)
