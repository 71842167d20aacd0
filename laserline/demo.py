"""The demo pipeline: synth -> prep -> inspect, on built-in synthetic data."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np

from .datasets.synthetic import GroundTruth, synth_nyu
from .geometry.gravity import angle_between_deg
from .outputs import write_image
from .prep.nyu import NyuPrepOptions, prep_nyu
from .records import RecordSet
from .viz.previews import sample_preview

__all__ = ["run_demo"]


def run_demo(out: Path, frames: int = 16, workers: int = 2, seed: int = 0, echo: Callable[[str], None] = print,
             train_iters: int = 300) -> list[str]:
    """Run the demo into out; returns the closing report lines. With torch installed (the [train]
    extra) it also trains the tiny model, evaluates it and draws the height-sweep plot."""
    out = Path(out)
    data = out / "synthetic-nyu"
    records = out / "records-test"
    echo(f"[1/4] synthesising {frames} frames -> {data}")
    synth_nyu(data, frames=frames, seed=seed, frames_per_room=2, progress=True)
    echo(f"[2/4] preparing the train and test splits -> {out / 'records-train'}, {records}")
    for split, target in (("train", out / "records-train"), ("test", records)):
        summary = prep_nyu(
            data / "nyu_depth_v2_labeled.mat",
            target,
            NyuPrepOptions(split=split, heights_m=(0.8, 0.4), sizes=((320, 256), (64, 48)), shard_size=4),
            data / "splits.mat",
            workers=workers,
        )
    for line in summary.lines():
        echo("  " + line)
    echo(f"[3/4] previews -> {records / 'previews'}")
    rs = RecordSet(records, verify=True)
    gt = GroundTruth(data / "ground_truth.h5")
    (records / "previews").mkdir(exist_ok=True)
    grav, height, flagged, hard = [], [], [], []
    paths = []
    for i in range(len(rs)):
        s = rs.sample(i)
        k = int(s["frame_id"]) - 1
        grav.append(angle_between_deg(s["gravity_cam"], gt.data["gravity_cam"][k]))
        height.append(abs(float(s["camera_height_m"]) - gt.data["camera_height_m"][k]))
        flagged.append(bool(json.loads(s["quality"])["flags"]))
        hard.append(bool(gt.data["hard_pose"][k]))
        if i < 4:
            p = records / "previews" / f"sample-{i:05d}.png"
            write_image(p, sample_preview(s)[..., ::-1])
            paths.append(p)
    report = [
        "done.",
        f"  synthetic NYU set:   {data} (nyu_depth_v2_labeled.mat, splits.mat, ground_truth.h5)",
        f"  records (0.8 m):     {records} ({len(rs)} samples, checksums verified)",
        f"  overlay (0.4 m):     {records / 'laser-0.40m'}",
        f"  previews:            {', '.join(str(p) for p in paths)}",
    ]
    for label, chosen in (("NYU-like poses", [i for i, h in enumerate(hard) if not h]),
                          ("hard poses (pitched up or at a close wall)", [i for i, h in enumerate(hard) if h])):
        if chosen:
            report.append(
                f"  against ground truth, {label}: {len(chosen)} samples ({sum(flagged[i] for i in chosen)} flagged): "
                f"gravity error median {np.median([grav[i] for i in chosen]):.2f} deg, camera height error median "
                f"{100 * np.median([height[i] for i in chosen]):.1f} cm")
    report.append(f"  look inside:         laserline inspect {records} --samples 0-{min(3, len(rs) - 1)}")
    report += _train_evaluate_sweep(out, records, train_iters, echo)
    return report


def _train_evaluate_sweep(out: Path, records: Path, iters: int, echo) -> list[str]:
    try:
        import torch  # noqa: F401
    except ImportError:
        return ["  model: skipped (torch is not installed: pip install -e '.[train]')"]
    from .evaluation.sweep import make_sweep, write_sweep_report
    from .model.evaluate import evaluate_checkpoint, evaluate_sweep, format_table
    from .model.train import CONFIGS, train

    echo(f"[4/4] training the tiny model for {iters} iterations, evaluating, height sweep")
    ck = train([str(out / "records-train")], out / "model-tiny", CONFIGS["tiny"], iters, overwrite=True)  # a demo re-runs
    result = evaluate_checkpoint(ck, records)
    sweep = make_sweep(records, out / "sweep", [round(0.1 + 0.2 * k, 2) for k in range(11)], mount_laser=True)
    paths = write_sweep_report(sweep, evaluate_sweep([ck], sweep), " (the demo's tiny model)")
    return [
        f"  model:               {ck} ({iters} iterations, tiny config, train split)",
        f"  test metrics ({result['images']} images; {result['protocol']}):",
        *("    " + line for line in format_table({"tiny": result}).splitlines()),
        f"  height sweep:        {', '.join(str(p) for p in paths)}",
    ]
