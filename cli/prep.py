"""``laserline prep-nyu``: the NYU labeled set -> training records."""

from __future__ import annotations

from pathlib import Path

import click

from . import main
from .options import SizeType, sensor_from_option


@main.command("prep-nyu")
@click.option("--mat", type=click.Path(path_type=Path), required=True, help="nyu_depth_v2_labeled.mat (MATLAB v7.3).")
@click.option("--splits", type=click.Path(path_type=Path), default=None, help="splits.mat (needed for --split train/test).")
@click.option("--split", type=click.Choice(["train", "test", "all"]), default="all", show_default=True)
@click.option("--frames", default=None, help="Only these 1-based NYU frame numbers, e.g. 1,2,10-20 (must lie in the split).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="Record set directory.")
@click.option("--height-m", "heights", type=float, multiple=True, default=(0.8,), show_default=True,
              help="Laser height above the floor (repeatable; the first goes in the base set, others in overlays).")
@click.option("--size", "sizes", type=SizeType(), multiple=True, help="Also store copies resized to WxH (repeatable).")
@click.option("--shard-size", type=click.IntRange(1), default=64, show_default=True)
@click.option("--workers", type=click.IntRange(1), default=1, show_default=True)
@click.option("--sensor", default="paper", show_default=True,
              help="Sensor preset (paper, hokuyo-utm30lx, sick-lms111, rplidar-a2) or key=value,... pairs.")
@click.option("--camera-height-m", type=float, default=None, help="Known camera height (skips the floor estimate).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sensor noise.")
def prep_nyu_cmd(mat, splits, split, frames, out, heights, sizes, shard_size, workers, sensor, camera_height_m, seed) -> None:
    """Gravity, floor, simulated laser scan(s) and reference depth for every frame, as sharded
    HDF5 records with a manifest. Re-running the same command resumes an interrupted run."""
    from laserline.prep.nyu import NyuPrepOptions, prep_nyu

    options = NyuPrepOptions(
        split=split,
        frames=_parse_frames(frames),
        heights_m=tuple(heights),
        sizes=tuple(sizes),
        shard_size=shard_size,
        sensor=sensor_from_option(sensor),
        camera_height_m=camera_height_m,
        seed=seed,
    )
    summary = prep_nyu(mat, out, options, splits, workers)
    for line in summary.lines():
        click.echo(line)


def _parse_frames(text: str | None) -> tuple[int, ...] | None:
    if not text:
        return None
    out: list[int] = []
    for part in text.split(","):
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-"))
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise click.BadParameter(f"{part!r} is not a frame number or range", param_hint="--frames") from None
    return tuple(out)
