"""The ablations of the paper's Table I on synthetic NYU-format rooms whose scale varies.

    python examples/ablation_synthetic.py --out /tmp/ablation            # 50 min on 2 shared cores
    python examples/ablation_synthetic.py --out /tmp/ablation --frames 60 --iters 300   # a quick look

Every room (with its camera poses and textures) is scaled by a log-uniform factor in
--scale-range, so the same image comes with different depths: RGB alone cannot know the scale,
the laser can. Steps: `synth nyu` -> `prep-nyu` (train and test splits, 64x48 copies) -> one
tiny-config training per row -> evaluation on the test split (Eigen crop, 10 m cap). Rows:

    reference alone        the rendered reference depth itself, no network
    rgb                    input RGB, bins over depth                (Laina-style baseline)
    rgb+ref                input RGB + reference, bins over depth    (no global skip)
    rgb+ref+skip, L_c      global skip (bins over the residual), classification loss only
    rgb+ref+skip           global skip, L_c + L_r                    (the paper's model, unrefined)
    rgb+ref+skip+refine    the same with the median-filter refinement

The table is printed and written (table.txt, table.json) under --out.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from laserline.evaluation.metrics import NYU_PROTOCOL, image_metrics, mean_metrics
from laserline.evaluation.report import format_table
from laserline.model.train import CONFIGS, train
from laserline.records import RecordSet
from laserline.sources.nyu.prep import NyuPrepOptions, prep_nyu
from laserline.synth.nyu import synth_nyu
from laserline.tasks.evaluate import evaluate_checkpoint

ROWS = {  # name: (use_reference, global_skip, regression, refine)
    "rgb": (False, False, True, False),
    "rgb+ref": (True, False, True, False),
    "rgb+ref+skip, L_c": (True, True, False, False),
    "rgb+ref+skip": (True, True, True, False),
}


def reference_alone(records: Path) -> dict:
    """The reference depth scored as a prediction (full resolution, the same protocol)."""
    rs = RecordSet(records)
    rows = []
    for i in range(len(rs)):
        s = rs.row(i, ["depth", "reference"])
        m = image_metrics(s["reference"], s["depth"], NYU_PROTOCOL)
        if m is not None:
            rows.append(m)
    return mean_metrics(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=600, help="synthetic frames in all (train and test rooms)")
    ap.add_argument("--iters", type=int, default=4000, help="training iterations per row (tiny config)")
    ap.add_argument("--scale-range", type=float, nargs=2, default=(0.6, 1.6))
    ap.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the paper's online augmentation (the tiny config's own default is off, for its short runs)",
    )
    ap.add_argument(
        "--lr-schedule",
        default="poly",
        choices=["constant", "poly", "step"],
        help="the tiny config's own is constant (best for its short runs); poly for longer ones",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out: Path = args.out
    t0 = time.perf_counter()
    synth = out / "synth"
    if not (synth / "ground_truth.h5").exists():
        print(f"synthesising {args.frames} frames, room scale {args.scale_range[0]}..{args.scale_range[1]}")
        synth_nyu(synth, args.frames, args.seed, frames_per_room=3, scale_range=tuple(args.scale_range), progress=True)
    mat, splits = synth / "nyu_depth_v2_labeled.mat", synth / "splits.mat"
    for split in ("train", "test"):
        s = prep_nyu(
            mat,
            out / split,
            NyuPrepOptions(split=split, sizes=((64, 48),), shard_size=32),
            splits,
            workers=args.workers,
        )
        print(f"{split}: {s.samples_written} samples")
    results: dict[str, dict] = {"reference alone": reference_alone(out / "test")}
    for name, (use_ref, skip, regression, _) in ROWS.items():
        cfg = CONFIGS["tiny"]
        cfg = replace(
            cfg,
            net=replace(cfg.net, use_reference=use_ref, global_skip=skip),
            regression=regression,
            lr_schedule=args.lr_schedule,
            augment=args.augment,
        )
        run = out / "runs" / name.replace(" ", "").replace(",", "_").replace("+", "-")
        ck = run / "checkpoint.pt"
        if not ck.exists():
            print(f"training {name} ({args.iters} iterations)")
            train([str(out / "train")], run, cfg, args.iters, seed=args.seed)
        results[name] = evaluate_checkpoint(ck, out / "test", refine=False)
        if name == "rgb+ref+skip":
            results["rgb+ref+skip+refine"] = evaluate_checkpoint(ck, out / "test", refine=True)
    table = format_table(results)
    ratio = results["rgb+ref+skip"]["rms"] / results["rgb"]["rms"]
    text = (
        f"{results['rgb']['images']} test images; {results['rgb']['protocol']}; tiny config, {args.iters} iterations, "
        f"{args.lr_schedule} rate, augmentation {'on' if args.augment else 'off'}; {args.frames} frames; "
        f"room scale {args.scale_range[0]}..{args.scale_range[1]}\n{table}\n"
        f"rms(rgb+ref+skip) / rms(rgb) = {ratio:.3f}  (the laser must pay: <= 0.5)\n"
        f"{time.perf_counter() - t0:.0f} s in all"
    )
    print(text)
    (out / "table.txt").write_text(text + "\n")
    (out / "table.json").write_text(
        json.dumps({k: {m: v for m, v in r.items()} for k, r in results.items()}, indent=2, default=str) + "\n"
    )


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
