"""``laserline train`` and ``laserline evaluate`` (need the [train] extra: torch)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import click
import numpy as np

from . import main


@main.command("train")
@click.option("--records", "records", multiple=True, required=True, type=click.Path(exists=True, file_okay=False))
@click.option("--config", "config_name", type=click.Choice(["paper", "small", "tiny"]), default="tiny", show_default=True)
@click.option("--iters", type=click.IntRange(1), default=300, show_default=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--device", default="cpu", show_default=True)
@click.option("--resume", type=click.Path(exists=True, dir_okay=False), default=None)
@click.option("--input", "input_kind", type=click.Choice(["rgb+ref", "rgb"]), default="rgb+ref", show_default=True)
@click.option("--global-skip/--no-global-skip", default=True, show_default=True)
@click.option("--loss", "loss_kind", type=click.Choice(["c+r", "c"]), default="c+r", show_default=True)
def train_cmd(records, config_name, iters, out, device, resume, input_kind, global_skip, loss_kind) -> None:
    """Train the residual-of-residual network on record sets (ablation switches as in Table I)."""
    from laserline.model.train import CONFIGS, train

    cfg = CONFIGS[config_name]
    cfg = replace(cfg, net=replace(cfg.net, use_reference=input_kind == "rgb+ref", global_skip=global_skip),
                  regression=loss_kind == "c+r")
    path = train(list(records), out, cfg, iters, device, resume)
    click.echo(f"checkpoint {path}; log {out / 'log.jsonl'}")


@main.command("evaluate")
@click.option("--checkpoint", "checkpoints", multiple=True, type=click.Path(exists=True, dir_okay=False), required=True,
              help="Repeatable with --sweep: one line per model in the plot.")
@click.option("--records", type=click.Path(exists=True, file_okay=False), default=None)
@click.option("--sweep", "sweep_dir", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="A sweep set from `laserline sweep`: metrics per height band, CSV and six-panel PNG.")
@click.option("--refine/--no-refine", default=True, show_default=True, help="Median-filter refinement.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False, path_type=Path), default=None)
@click.option("--device", default="cpu", show_default=True)
def evaluate_cmd(checkpoints, records, sweep_dir, refine, json_out, device) -> None:
    """Score checkpoints on test records: rms, rel, log10, delta1-3, per image then averaged."""
    from laserline.model.evaluate import evaluate_checkpoint, evaluate_sweep, format_table

    if sweep_dir is not None:
        from laserline.evaluation.sweep import plot_sweep, write_sweep_csv

        rows = evaluate_sweep(list(checkpoints), sweep_dir, refine, device)
        write_sweep_csv(sweep_dir / "sweep.csv", rows)
        plot_sweep(sweep_dir / "sweep.png", rows, f"height sweep ({len(checkpoints)} model(s), refinement {'on' if refine else 'off'})")
        for r in rows:
            click.echo(f"{r['model']:<20} {r['height_m']:5.2f} m  {r['pixels']:>8} px  rms {r['rms']:.3f}  rel {r['rel']:.3f}  d1 {r['delta1']:.3f}")
        click.echo(f"wrote {sweep_dir / 'sweep.csv'} and {sweep_dir / 'sweep.png'}")
        return
    if records is None or len(checkpoints) != 1:
        raise click.UsageError("give one --checkpoint and --records, or --sweep")
    checkpoint = checkpoints[0]
    r = evaluate_checkpoint(checkpoint, records, refine, device=device)
    click.echo(f"{r['images']} images; {r['protocol']}; refinement {'on' if refine else 'off'}")
    click.echo(format_table({Path(checkpoint).parent.name: r}))
    if json_out:
        json_out.write_text(json.dumps(r, indent=2) + "\n")
        click.echo(f"wrote {json_out}")


@main.command("predict")
@click.option("--checkpoint", type=click.Path(exists=True, dir_okay=False), required=True)
@click.option("--records", type=click.Path(exists=True, file_okay=False), required=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--refine/--no-refine", default=True, show_default=True)
@click.option("--limit", type=click.IntRange(1), default=None, help="Only the first N samples.")
@click.option("--device", default="cpu", show_default=True)
def predict_cmd(checkpoint, records, out, refine, limit, device) -> None:
    """Predicted depth per sample: 16-bit PNG in millimetres, and a colour image beside it."""
    from laserline.model.evaluate import predict_records

    paths = predict_records(checkpoint, records, out, refine, device, limit)
    click.echo(f"wrote {len(paths)} depth maps (uint16 mm) and colour images to {out}")


@main.command("sweep")
@click.option("--records", type=click.Path(exists=True, file_okay=False), required=True, help="Test records.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--heights", default="0.1:2.1:0.2", show_default=True, help="start:stop:step in metres (stop included).")
@click.option("--band-m", type=float, default=0.05, show_default=True, help="Half-width of each height band.")
def sweep_cmd(records, out, heights, band_m) -> None:
    """The evaluation sets of the paper's Figure 6: pixels in a thin band at each height above
    the floor. New reference maps with the laser at each height: prep-nyu --height-m (overlays)."""
    from laserline.evaluation.sweep import make_sweep

    try:
        a, b, c = (float(x) for x in heights.split(":"))
    except ValueError:
        raise click.BadParameter(f"{heights!r} is not start:stop:step", param_hint="--heights") from None
    hs = [round(h, 6) for h in np.arange(a, b + c / 2, c)]
    make_sweep(records, out, hs, band_m)
    click.echo(f"sweep set {out}: {len(hs)} heights {hs[0]}..{hs[-1]} m, band +-{band_m} m")
