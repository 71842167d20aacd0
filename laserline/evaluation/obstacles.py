"""Scores of obstacle maps (geometry.obstacles) against the ground truth's map (numpy only).

Per frame and source, over the *scored bearings*: the bins inside the camera's horizontal field
of view where the ground truth's depth has looked at all (its ``observed_m`` is finite: some
point at or below the band's top, floor included, lies in the bin). With s the source's range,
t the truth's (NaN = nothing in the band) and tau the tolerance:

- range MAE, RMSE: |s - t| over the scored bins where both have a range;
- unsafe-miss rate: of the bins where the truth has an obstacle, the share where the source sees
  free space (s NaN) or an obstacle farther than t + tau: a robot trusting it would drive into it
  (``unsafe_no_return`` counts the first kind);
- seen rate: of those bins, the share with |s - t| <= tau (how much of the truth's obstacles the
  source sees where they are); the rest (s < t - tau) are early returns;
- false-alarm rate: of the scored bins where the source reports an obstacle, the share where it
  lies nearer by more than tau than anything the truth has there: s < T - tau, with T = t where
  the truth has an obstacle, else T = the farthest range the truth has looked at in that bin
  (``observed_m``): a phantom obstacle in space the truth sees free. A source return beyond what
  the truth has looked at, or nearer than the nearest point it sees in that bin (under the
  image's bottom edge: ``looked_from_m``), is never a false alarm;
- grid precision, recall, IoU: occupied cells against the truth's, over the cells whose centre
  lies in the camera's view and within the range limit.

Counts are summed over frames, then turned into rates (each bin or cell counts once: "pooled");
the per-frame CSV holds each frame's own rates. ``ObstacleProtocol.describe`` states it all.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass

import numpy as np

from ..geometry.obstacles import DEFAULT_CELL_M, DEFAULT_MAX_HEIGHT_M, DEFAULT_MIN_HEIGHT_M, DEFAULT_RANGE_M

__all__ = [
    "ObstacleProtocol",
    "COUNT_NAMES",
    "SCORE_NAMES",
    "scan_counts",
    "grid_counts",
    "scores_from_counts",
    "add_counts",
    "write_scores_csv",
]

DEFAULT_TOLERANCE_M = 0.10


@dataclass(frozen=True)
class ObstacleProtocol:
    """The band, the grid, the range limit and the tolerance of an obstacle-map evaluation."""

    max_height_m: float = DEFAULT_MAX_HEIGHT_M
    min_height_m: float = DEFAULT_MIN_HEIGHT_M
    cell_m: float = DEFAULT_CELL_M
    tolerance_m: float = DEFAULT_TOLERANCE_M
    range_m: float = DEFAULT_RANGE_M

    def __post_init__(self) -> None:
        if not (0 <= self.min_height_m < self.max_height_m <= 10):
            raise ValueError(f"the band ({self.min_height_m}, {self.max_height_m}] m needs 0 <= min < max <= 10")
        if not (0 < self.cell_m <= 1):
            raise ValueError(f"cell_m {self.cell_m} is not in (0, 1] m")
        if not (0 <= self.tolerance_m <= 1):
            raise ValueError(f"tolerance_m {self.tolerance_m} is not in [0, 1] m")
        if not (0 < self.range_m <= 100):
            raise ValueError(f"range_m {self.range_m} is not in (0, 100] m")

    def describe(self) -> str:
        return (
            f"obstacles: band ({self.min_height_m:g}, {self.max_height_m:g}] m above the floor, ranges from the "
            f"camera's vertical axis up to {self.range_m:g} m, bins of the records' laser inside the camera's view "
            f"where the ground truth looked; tau {self.tolerance_m:g} m; unsafe miss = truth obstacle, source free "
            f"or farther by > tau; false alarm = source obstacle nearer by > tau than the truth's obstacle or, "
            f"where it has none, than the farthest it looked (and not nearer than the nearest it looked); "
            f"grid {self.cell_m:g} m cells in the view; counts "
            f"pooled over frames"
        )


COUNT_NAMES = (
    "bins",
    "truth_obstacle_bins",
    "source_obstacle_bins",
    "both_bins",
    "abs_err_sum",
    "sq_err_sum",
    "unsafe_miss",
    "unsafe_no_return",
    "seen",
    "false_alarm",
    "cells",
    "tp",
    "fp",
    "fn",
)
SCORE_NAMES = (
    "range_mae_m",
    "range_rmse_m",
    "unsafe_miss_rate",
    "seen_rate",
    "false_alarm_rate",
    "grid_precision",
    "grid_recall",
    "grid_iou",
)


def scan_counts(
    source_m: np.ndarray,
    truth_m: np.ndarray,
    truth_observed_m: np.ndarray,
    in_view: np.ndarray,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    truth_looked_from_m: np.ndarray | None = None,
) -> dict[str, float]:
    """Counts of one frame's virtual scans (B,) (see the module docstring): source and truth
    ranges (NaN = nothing in the band), the truth's observed range (NaN = not looked), in_view (B,)
    bool, and the nearest range the truth looked at (None: from the camera's axis on)."""
    s, t, o = (np.asarray(a, np.float64) for a in (source_m, truth_m, truth_observed_m))
    near = np.zeros_like(o) if truth_looked_from_m is None else np.asarray(truth_looked_from_m, np.float64)
    if not (s.shape == t.shape == o.shape == near.shape == np.shape(in_view)):
        raise ValueError(
            f"source {s.shape}, truth {t.shape}, observed {o.shape}, looked-from {near.shape} and in_view "
            f"{np.shape(in_view)} differ"
        )
    scored = np.asarray(in_view, bool) & np.isfinite(o)
    has_t, has_s = scored & np.isfinite(t), scored & np.isfinite(s)
    both = has_t & has_s
    err = np.abs(s[both] - t[both])
    with np.errstate(invalid="ignore"):
        unsafe = has_t & (~np.isfinite(s) | (s > t + tolerance_m))
        seen = both & (np.abs(s - t) <= tolerance_m)
        free_to = np.where(np.isfinite(t), t, o)
        false_alarm = has_s & (s < free_to - tolerance_m) & (s >= near - tolerance_m)
    return {
        "bins": int(scored.sum()),
        "truth_obstacle_bins": int(has_t.sum()),
        "source_obstacle_bins": int(has_s.sum()),
        "both_bins": int(both.sum()),
        "abs_err_sum": float(err.sum()),
        "sq_err_sum": float((err**2).sum()),
        "unsafe_miss": int(unsafe.sum()),
        "unsafe_no_return": int((unsafe & ~np.isfinite(s)).sum()),
        "seen": int(seen.sum()),
        "false_alarm": int(false_alarm.sum()),
    }


def grid_counts(source: np.ndarray, truth: np.ndarray, view: np.ndarray) -> dict[str, int]:
    """Cell counts of one frame's occupancy grids (rows, cols) over the ``view`` cells (bool)."""
    src, tru, v = np.asarray(source) > 0, np.asarray(truth) > 0, np.asarray(view, bool)
    if not (src.shape == tru.shape == v.shape):
        raise ValueError(f"grids {src.shape}, {tru.shape} and view {v.shape} differ")
    return {
        "cells": int(v.sum()),
        "tp": int((src & tru & v).sum()),
        "fp": int((src & ~tru & v).sum()),
        "fn": int((~src & tru & v).sum()),
    }


def add_counts(a: dict, b: dict) -> dict:
    """The sum of two count dicts (a frame's into a running total)."""
    return {k: a.get(k, 0) + b.get(k, 0) for k in COUNT_NAMES}


def _ratio(num: float, den: float) -> float:
    return float(num) / den if den > 0 else float("nan")


def scores_from_counts(c: dict) -> dict[str, float]:
    """Rates from (summed) counts; NaN where a rate has nothing to count."""
    return {
        "range_mae_m": _ratio(c["abs_err_sum"], c["both_bins"]),
        "range_rmse_m": float(np.sqrt(_ratio(c["sq_err_sum"], c["both_bins"]))),
        "unsafe_miss_rate": _ratio(c["unsafe_miss"], c["truth_obstacle_bins"]),
        "seen_rate": _ratio(c["seen"], c["truth_obstacle_bins"]),
        "false_alarm_rate": _ratio(c["false_alarm"], c["source_obstacle_bins"]),
        "grid_precision": _ratio(c["tp"], c["tp"] + c["fp"]),
        "grid_recall": _ratio(c["tp"], c["tp"] + c["fn"]),
        "grid_iou": _ratio(c["tp"], c["tp"] + c["fp"] + c["fn"]),
    }


def write_scores_csv(path: str | os.PathLike, rows: list[dict], lead: tuple[str, ...]) -> None:
    """Rows of ``lead`` columns, then the scores and the counts, as CSV (floats to 6 digits)."""
    fields = [*lead, *SCORE_NAMES, *COUNT_NAMES]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
