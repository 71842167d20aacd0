"""Depth metrics as Liao et al. (ICRA 2017) report them, after Eigen et al. (NIPS 2014).

Per image, over the valid pixels (ground truth > 0, inside the crop, under the cap; the
prediction clipped to [min_depth, cap]):

- rms    = sqrt(mean((d - d*)^2))            metres
- rel    = mean(|d - d*| / d*)
- log10  = mean(|log10 d - log10 d*|)
- delta_k = share of pixels with max(d / d*, d* / d) < 1.25^k, k = 1, 2, 3

then averaged over images (not pooled over pixels).

KITTI's depth benchmark metrics (``kitti_sums`` / ``kitti_metrics``), as the official devkit
(devkit_depth, cpp/evaluate_depth.cpp, ``depthError``) computes them per image over the valid
ground-truth pixels, e = d - d* in metres, natural logs:

- MAE  = mean(|e|)            RMSE  = sqrt(mean(e^2))              reported in mm (x 1000)
- iMAE = mean(|1/d - 1/d*|)   iRMSE = sqrt(mean((1/d - 1/d*)^2))   reported in 1/km (x 1000)
- SILog = sqrt(mean(g^2) - mean(g)^2), g = log d* - log d; the devkit returns it unscaled, the
  benchmark's tables show it x 100, as printed here
- AbsRel = mean(|e| / d*), SqRel = mean(e^2 / d*^2) (the devkit divides by d*^2, unlike Eigen's
  squared relative error e^2 / d*): printed in per cent, as the benchmark's tables show them

and the image means are averaged over images (the devkit's ``statMean``). ``pooled`` gives the
same metrics over every scored pixel of every image at once, for comparison. The devkit sums in
float32; here every sum is float64. Pixels: those of the evaluation protocol (crop, depth range),
the same as the paper's metrics; the devkit itself scores every valid pixel of its maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "METRIC_NAMES",
    "NYU_EIGEN_CROP",
    "NYU_MAX_DEPTH_M",
    "KITTI_MAX_DEPTH_M",
    "EvalProtocol",
    "NYU_PROTOCOL",
    "KITTI_PROTOCOL",
    "protocol_for",
    "garg_crop",
    "eigen_crop_nyu",
    "scored_mask",
    "image_metrics",
    "mean_metrics",
    "KITTI_METRIC_NAMES",
    "KITTI_METRIC_UNITS",
    "KittiSums",
    "kitti_sums",
    "kitti_metrics",
    "kitti_summary",
]

METRIC_NAMES = ("rms", "rel", "log10", "delta1", "delta2", "delta3")

# Eigen's NYU crop on the 640x480 frame as the field applies it (BTS and its successors:
# eval_mask[45:471, 41:601], 0-based, end exclusive).
NYU_EIGEN_CROP = (45, 471, 41, 601)  # top, bottom, left, right
NYU_MAX_DEPTH_M = 10.0
# Garg et al. (ECCV 2016) crop for KITTI, as fractions of the image height and width.
GARG_CROP_FRACTIONS = (0.40810811, 0.99189189, 0.03594771, 0.96405229)
KITTI_MAX_DEPTH_M = 80.0


def eigen_crop_nyu(height: int, width: int) -> np.ndarray:
    """(H, W) bool mask of Eigen's NYU crop, scaled from 640x480 to the given size."""
    top, bottom, left, right = NYU_EIGEN_CROP
    sy, sx = height / 480.0, width / 640.0
    mask = np.zeros((height, width), bool)
    mask[int(round(top * sy)) : int(round(bottom * sy)), int(round(left * sx)) : int(round(right * sx))] = True
    return mask


def garg_crop(height: int, width: int) -> np.ndarray:
    """(H, W) bool mask of Garg's KITTI crop (the fractions used by monodepth2 and others)."""
    t, b, l, r = GARG_CROP_FRACTIONS
    mask = np.zeros((height, width), bool)
    mask[int(t * height) : int(b * height), int(l * width) : int(r * width)] = True
    return mask


@dataclass(frozen=True)
class EvalProtocol:
    """Crop and depth range of an evaluation, stated in every report."""

    name: str
    crop: str  # "eigen_nyu" | "garg" | "none"
    min_depth_m: float
    max_depth_m: float

    def mask(self, height: int, width: int) -> np.ndarray:
        if self.crop == "eigen_nyu":
            return eigen_crop_nyu(height, width)
        if self.crop == "garg":
            return garg_crop(height, width)
        if self.crop == "none":
            return np.ones((height, width), bool)
        raise ValueError(f"unknown crop {self.crop!r}")

    def describe(self) -> str:
        return f"{self.name}: crop {self.crop}, depth {self.min_depth_m:g}-{self.max_depth_m:g} m"


NYU_PROTOCOL = EvalProtocol("nyu", "eigen_nyu", 1e-3, NYU_MAX_DEPTH_M)
KITTI_PROTOCOL = EvalProtocol("kitti", "garg", 1e-3, KITTI_MAX_DEPTH_M)


PROTOCOLS = {"nyu": NYU_PROTOCOL, "kitti": KITTI_PROTOCOL}


def protocol_for(dataset: str | None) -> EvalProtocol:
    """The standard protocol of a record set's dataset (sources.registry: KITTI's for KITTI raw,
    NYU's for the NYU sets and robot bags); LaserlineError for a dataset laserline does not prepare."""
    from ..sources.registry import by_dataset

    return PROTOCOLS[by_dataset(dataset).protocol]


def scored_mask(gt_m: np.ndarray, protocol: EvalProtocol, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the pixels an image is scored on (ground truth inside the protocol's depth
    range and crop, and inside ``valid`` where given)."""
    gt = np.asarray(gt_m, dtype=np.float64)
    m = (gt > protocol.min_depth_m) & (gt < protocol.max_depth_m) & protocol.mask(*gt.shape)
    if valid is not None:
        m &= np.asarray(valid, bool)
    return m


def scored_pixels(
    pred_m: np.ndarray, gt_m: np.ndarray, protocol: EvalProtocol, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray] | None:
    """(prediction clipped to the protocol's depth range, ground truth) at the protocol's scored
    pixels (and ``valid``), float64 (P,) each; None where no pixel is scored."""
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} differ in shape")
    m = scored_mask(gt, protocol, valid)
    if not m.any():
        return None
    return np.clip(pred[m], protocol.min_depth_m, protocol.max_depth_m), gt[m]


def image_metrics(
    pred_m: np.ndarray, gt_m: np.ndarray, protocol: EvalProtocol = NYU_PROTOCOL, valid: np.ndarray | None = None
) -> dict[str, float] | None:
    """The six metrics of one image (see the module doc), or None if no pixel is valid.

    pred_m, gt_m: (H, W) metres, the same size; gt 0 = missing. valid: extra (H, W) mask.
    """
    scored = scored_pixels(pred_m, gt_m, protocol, valid)
    if scored is None:
        return None
    d, g = scored
    ratio = np.maximum(d / g, g / d)
    return {
        "rms": float(np.sqrt(np.mean((d - g) ** 2))),
        "rel": float(np.mean(np.abs(d - g) / g)),
        "log10": float(np.mean(np.abs(np.log10(d) - np.log10(g)))),
        "delta1": float(np.mean(ratio < 1.25)),
        "delta2": float(np.mean(ratio < 1.25**2)),
        "delta3": float(np.mean(ratio < 1.25**3)),
    }


def mean_metrics(per_image: list[dict[str, float] | None]) -> dict[str, float]:
    """Average of per-image metrics (images without a valid pixel left out), plus the count."""
    rows = [r for r in per_image if r is not None]
    if not rows:
        raise ValueError("no image had a valid pixel")
    out = {k: float(np.mean([r[k] for r in rows])) for k in METRIC_NAMES}
    out["images"] = len(rows)
    return out


# -- KITTI's depth benchmark (see the module doc) -------------------------------------------------

KITTI_METRIC_NAMES = ("mae", "rmse", "imae", "irmse", "silog", "absrel", "sqrel")
KITTI_METRIC_UNITS = {
    "mae": "mm",
    "rmse": "mm",
    "imae": "1/km",
    "irmse": "1/km",
    "silog": "100 log",
    "absrel": "%",
    "sqrel": "%",
}
_SUM_FIELDS = ("abs", "sq", "inv_abs", "inv_sq", "log", "log_sq", "rel_abs", "rel_sq")


@dataclass(frozen=True)
class KittiSums:
    """The devkit's per-image sums over ``pixels`` scored pixels (metres, 1/m, natural log):
    sum |e|, sum e^2, sum |1/d - 1/d*|, sum (1/d - 1/d*)^2, sum g, sum g^2 (g = log d* - log d),
    sum |e|/d*, sum e^2/d*^2. Sums of several images add (``+``): their metrics are pooled."""

    pixels: int
    abs: float = 0.0
    sq: float = 0.0
    inv_abs: float = 0.0
    inv_sq: float = 0.0
    log: float = 0.0
    log_sq: float = 0.0
    rel_abs: float = 0.0
    rel_sq: float = 0.0

    def __add__(self, other: KittiSums) -> KittiSums:
        return KittiSums(self.pixels + other.pixels, *(getattr(self, f) + getattr(other, f) for f in _SUM_FIELDS))


def kitti_sums(
    pred_m: np.ndarray, gt_m: np.ndarray, protocol: EvalProtocol = KITTI_PROTOCOL, valid: np.ndarray | None = None
) -> KittiSums | None:
    """The devkit's sums of one image (pred_m, gt_m: (H, W) metres, gt 0 = missing), over the
    protocol's pixels (and ``valid``), the prediction clipped to the protocol's depth range as
    for the paper's metrics; None where no pixel is scored."""
    scored = scored_pixels(pred_m, gt_m, protocol, valid)
    if scored is None:
        return None
    d, g = scored
    e = d - g
    ie = 1.0 / d - 1.0 / g
    lg = np.log(g) - np.log(d)
    return KittiSums(
        len(d),
        float(np.abs(e).sum()),
        float((e * e).sum()),
        float(np.abs(ie).sum()),
        float((ie * ie).sum()),
        float(lg.sum()),
        float((lg * lg).sum()),
        float((np.abs(e) / g).sum()),
        float((e * e / (g * g)).sum()),
    )


def kitti_metrics(s: KittiSums) -> dict[str, float]:
    """The benchmark's metrics, in its units (KITTI_METRIC_UNITS), from the sums of one image
    (the devkit's per-image values) or of several (pooled over their pixels)."""
    n = float(s.pixels)
    if n <= 0:
        raise ValueError("no scored pixel")
    mean_log = s.log / n
    return {
        "mae": 1000.0 * s.abs / n,
        "rmse": 1000.0 * np.sqrt(s.sq / n),
        "imae": 1000.0 * s.inv_abs / n,
        "irmse": 1000.0 * np.sqrt(s.inv_sq / n),
        "silog": 100.0 * float(np.sqrt(max(s.log_sq / n - mean_log * mean_log, 0.0))),
        "absrel": 100.0 * s.rel_abs / n,
        "sqrel": 100.0 * s.rel_sq / n,
    }


def kitti_summary(per_image: list[KittiSums | None]) -> dict:
    """{"per_image_mean": the devkit's mean over images of the per-image metrics,
    "pooled": the metrics over all scored pixels at once, "images", "pixels"} (images with no
    scored pixel left out; ValueError if none is left)."""
    rows = [s for s in per_image if s is not None]
    if not rows:
        raise ValueError("no image had a scored pixel")
    each = [kitti_metrics(s) for s in rows]
    total = rows[0]
    for s in rows[1:]:
        total = total + s
    return {
        "per_image_mean": {k: float(np.mean([m[k] for m in each])) for k in KITTI_METRIC_NAMES},
        "pooled": kitti_metrics(total),
        "images": len(rows),
        "pixels": total.pixels,
    }
