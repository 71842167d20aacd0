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
@click.option("--frames", type=click.IntRange(1, 100_000), default=20, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--frames-per-room", type=click.IntRange(1), default=4, show_default=True)
@click.option("--laser-height-m", "heights", type=float, multiple=True, default=(0.8,), show_default=True,
              help="Heights of the true 2D laser stored in ground_truth.h5 (repeatable).")
@click.option("--sensor", default="paper", show_default=True, help="Sensor preset or key=value,... pairs.")
@click.option("--scale-range", default="1:1", show_default=True,
              help="LOW:HIGH: each room scaled by a log-uniform factor, textures with it (one image cannot tell the scale).")
def synth_nyu_cmd(out: Path, frames: int, seed: int, frames_per_room: int, heights: tuple[float, ...], sensor: str,
                  scale_range: str) -> None:
    """Rooms with furniture and clutter, NYU colour camera, 640x480: nyu_depth_v2_labeled.mat
    (MATLAB v7.3), splits.mat and ground_truth.h5."""
    from laserline.datasets.synthetic import synth_nyu

    try:
        lo, hi = (float(v) for v in scale_range.split(":"))
    except ValueError:
        raise click.BadParameter(f"{scale_range!r} is not LOW:HIGH", param_hint="--scale-range") from None
    if not 0.1 <= lo <= hi <= 10:
        raise click.BadParameter(f"{scale_range!r}: need 0.1 <= LOW <= HIGH <= 10", param_hint="--scale-range")
    if not heights or not all(0 < h <= 10 for h in heights):
        raise click.BadParameter(f"{', '.join(map(str, heights))}: heights must be in (0, 10] m", param_hint="--laser-height-m")
    synth_nyu(out, frames, seed, frames_per_room, tuple(heights), sensor_from_option(sensor), progress=True,
              scale_range=(lo, hi))
    click.echo(f"wrote {out / 'nyu_depth_v2_labeled.mat'}, {out / 'splits.mat'}, {out / 'ground_truth.h5'}")


@synth.command("kitti")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output KITTI raw root.")
@click.option("--frames", type=click.IntRange(1, 10_000), default=10, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def synth_kitti_cmd(out: Path, frames: int, seed: int) -> None:
    """A street (road, kerbs, facades, parked cars, poles, trees) seen by an HDL-64E model and
    camera 2 with a real 2011_09_26 calibration, written as a KITTI raw tree, plus ground_truth.h5."""
    from laserline.datasets.synthetic_streets import synth_kitti

    synth_kitti(out, frames, seed, progress=True)
    click.echo(f"wrote {out / '2011_09_26'} (drive 0001, {frames} frames) and {out / 'ground_truth.h5'}")


@synth.command("nyu-raw")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Output folder of scene folders.")
@click.option("--scenes", type=click.IntRange(1, 10_000), default=3, show_default=True)
@click.option("--frames-per-scene", type=click.IntRange(2, 100_000), default=10, show_default=True, help="Depth frames per scene.")
@click.option("--fps", type=float, default=10.0, show_default=True, help="Depth frame rate (colour and accelerometer drift against it).")
@click.option("--test-scenes", type=click.IntRange(0), default=1, show_default=True, help="Scenes put in the test split.")
@click.option("--seed", type=int, default=0, show_default=True)
def synth_nyu_raw_cmd(out: Path, scenes: int, frames_per_scene: int, fps: float, test_scenes: int, seed: int) -> None:
    """Rooms filmed along a short path, written as NYU raw scenes (r-*.ppm through the colour lens,
    d-*.pgm 11-bit disparity through the depth lens, a-*.dump accelerometer records, unsynchronised
    times), with a labeled .mat and splits.mat naming the scenes, and ground_truth_raw.h5."""
    from laserline.datasets.synthetic_raw import synth_nyu_raw

    if not 0.5 <= fps <= 120:
        raise click.BadParameter(f"{fps} is not a frame rate in [0.5, 120]", param_hint="--fps")
    if test_scenes > scenes:
        raise click.BadParameter(f"{test_scenes} test scenes of {scenes}", param_hint="--test-scenes")
    synth_nyu_raw(out, scenes, frames_per_scene, seed, fps, test_scenes, progress=True)
    click.echo(f"wrote {scenes} raw scenes, nyu_depth_v2_labeled.mat, splits.mat and ground_truth_raw.h5 under {out}")
