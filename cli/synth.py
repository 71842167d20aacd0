"""``laserline synth nyu``: synthetic rooms written as a real NYU labeled set."""

from __future__ import annotations

from pathlib import Path

import click

from . import main
from .options import sensor_from_option


@main.group()
def synth() -> None:
    """Write synthetic scenes with exact ground truth in the datasets' real formats."""


@synth.command("nyu")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output directory.")
@click.option("--frames", type=click.IntRange(1), default=20, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--frames-per-room", type=click.IntRange(1), default=4, show_default=True)
@click.option("--laser-height-m", "heights", type=float, multiple=True, default=(0.8,), show_default=True,
              help="Heights of the true 2D laser stored in ground_truth.h5 (repeatable).")
@click.option("--sensor", default="paper", show_default=True, help="Sensor preset or key=value,... pairs.")
def synth_nyu_cmd(out: Path, frames: int, seed: int, frames_per_room: int, heights: tuple[float, ...], sensor: str) -> None:
    """Rooms with furniture and clutter, NYU colour camera, 640x480: nyu_depth_v2_labeled.mat
    (MATLAB v7.3), splits.mat and ground_truth.h5."""
    from laserline.datasets.synthetic import synth_nyu

    synth_nyu(out, frames, seed, frames_per_room, tuple(heights), sensor_from_option(sensor), progress=True)
    click.echo(f"wrote {out / 'nyu_depth_v2_labeled.mat'}, {out / 'splits.mat'}, {out / 'ground_truth.h5'}")


@synth.command("kitti")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output KITTI raw root.")
@click.option("--frames", type=click.IntRange(1), default=10, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def synth_kitti_cmd(out: Path, frames: int, seed: int) -> None:
    """A street (road, kerbs, facades, parked cars, poles, trees) seen by an HDL-64E model and
    camera 2 with a real 2011_09_26 calibration, written as a KITTI raw tree, plus ground_truth.h5."""
    from laserline.datasets.synthetic_streets import synth_kitti

    synth_kitti(out, frames, seed, progress=True)
    click.echo(f"wrote {out / '2011_09_26'} (drive 0001, {frames} frames) and {out / 'ground_truth.h5'}")
