"""Height sweeps (the paper's Figure 6), scored: metrics over the pixels whose ground-truth 3D
point lies in a thin band at each height above the floor (the "band" set, under the records' own
laser), and over the whole image with the laser mounted at each height (the "mounted" set); the
CSV and the plots. The sweep set itself is made by tasks.sweep.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from .metrics import METRIC_NAMES, EvalProtocol, image_metrics, mean_metrics

__all__ = ["SWEEP_SETS", "SweepScores", "write_sweep_csv", "write_sweep_report", "plot_sweep"]


SWEEP_SETS = ("band", "mounted")


class SweepScores:
    """Metrics per height of a sweep, accumulated image by image (numpy only).

    Set "band": the pixels whose ground-truth point lies within ``band_half_width_m`` of each
    height, under the records' own laser. Set "mounted": the whole image, with the reference
    of the laser mounted at each height; frames whose mounted laser sees nothing are left out."""

    def __init__(self, heights_m: list[float], band_half_width_m: float, protocol: EvalProtocol) -> None:
        self.heights_m, self.half_width, self.protocol = list(heights_m), float(band_half_width_m), protocol
        self.per = {(kind, h): [] for kind in SWEEP_SETS for h in self.heights_m}
        self.pixels = {key: 0 for key in self.per}

    def _scored(self, gt: np.ndarray) -> np.ndarray:
        p = self.protocol
        return p.mask(*gt.shape) & (gt > p.min_depth_m) & (gt < p.max_depth_m)

    def add_band(self, pred_m: np.ndarray, gt_m: np.ndarray, height_above_floor_m: np.ndarray) -> None:
        """One image under the recorded laser: scored in the band at every height."""
        scored = self._scored(gt_m)
        for h in self.heights_m:
            band = np.abs(height_above_floor_m - h) <= self.half_width
            self.pixels["band", h] += int((band & scored).sum())  # the pixels actually scored
            self.per["band", h].append(image_metrics(pred_m, gt_m, self.protocol, valid=band))

    def add_mounted(self, k: int, pred_m: np.ndarray, gt_m: np.ndarray) -> None:
        """One image with the laser mounted at height ``heights_m[k]``: scored on the whole image."""
        h = self.heights_m[k]
        self.pixels["mounted", h] += int(self._scored(gt_m).sum())
        self.per["mounted", h].append(image_metrics(pred_m, gt_m, self.protocol))

    def rows(self, model: str, sets: tuple[str, ...] = SWEEP_SETS) -> list[dict]:
        """CSV rows: model, set, height_m, pixels and the mean metrics (NaN where nothing was scored)."""
        out = []
        for kind in sets:
            for h in self.heights_m:
                valid_rows = [r for r in self.per[kind, h] if r is not None]
                m = mean_metrics(valid_rows) if valid_rows else {n: float("nan") for n in METRIC_NAMES}
                out.append(
                    {
                        "model": model,
                        "set": kind,
                        "height_m": h,
                        "pixels": self.pixels[kind, h],
                        **{n: m[n] for n in METRIC_NAMES},
                    }
                )
        return out


def write_sweep_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["model", "set", "height_m", "pixels", *METRIC_NAMES])
        w.writeheader()
        for r in rows:
            w.writerow(r)


SET_TITLES = {
    "band": "pixels in a band at each height, laser as recorded",
    "mounted": "whole image, laser mounted at each height",
}


def write_sweep_report(sweep_dir: str | os.PathLike, rows: list[dict], note: str = "") -> list[Path]:
    """sweep.csv, and a six-panel plot per set: sweep.png (band), sweep_mounted.png; their paths."""
    d = Path(sweep_dir)
    write_sweep_csv(d / "sweep.csv", rows)
    paths = [d / "sweep.csv"]
    for kind in sorted({r["set"] for r in rows}):
        png = d / ("sweep.png" if kind == "band" else f"sweep_{kind}.png")
        plot_sweep(png, [r for r in rows if r["set"] == kind], f"{SET_TITLES.get(kind, kind)}{note}")
        paths.append(png)
    return paths


def plot_sweep(path: str | os.PathLike, rows: list[dict], title: str) -> None:
    """Six panels (rms, rel, log10, delta1-3 against height), one line per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    models = sorted({r["model"] for r in rows})
    for ax, name in zip(axes.ravel(), METRIC_NAMES):
        for m in models:
            pts = sorted((r["height_m"], r[name]) for r in rows if r["model"] == m and r[name] == r[name])
            if pts:
                ax.plot(*zip(*pts), marker="o", label=m)
        ax.set_xlabel("height above floor (m)")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
