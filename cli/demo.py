"""``laserline demo``: the pipeline on built-in synthetic data, in a few minutes on 2 cores."""

from __future__ import annotations

from pathlib import Path

import click

from . import main


@main.command("demo")
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path), default=Path("laserline-demo"), show_default=True
)
@click.option("--frames", type=click.IntRange(2), default=16, show_default=True)
@click.option("--workers", type=click.IntRange(1), default=2, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--train-iters", type=click.IntRange(1), default=300, show_default=True)
def demo_cmd(out: Path, frames: int, workers: int, seed: int, train_iters: int) -> None:
    """Synthesise a small NYU-format set, prepare train and test records at 0.8 m (plus a 0.4 m
    overlay and resized copies), write previews, and (with torch) train the tiny model, evaluate
    it and draw the height-sweep plot; prints where everything went."""
    from laserline.tasks.demo import run_demo

    for line in run_demo(out, frames, workers, seed, echo=click.echo, train_iters=train_iters):
        click.echo(line)
