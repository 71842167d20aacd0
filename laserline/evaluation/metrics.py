"""Depth metrics as Liao et al. (ICRA 2017) report them, after Eigen et al. (NIPS 2014).

Per image, over the valid pixels (ground truth > 0, inside the crop, under the cap; the
prediction clipped to [min_depth, cap]):

- rms    = sqrt(mean((d - d*)^2))            metres
- rel    = mean(|d - d*| / d*)
- log10  = mean(|log10 d - log10 d*|)
- delta_k = share of pixels with max(d / d*, d* / d) < 1.25^k, k = 1, 2, 3

then averaged over images (not pooled over pixels).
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
    "image_metrics",
    "mean_metrics",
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


def protocol_for(dataset: str | None) -> EvalProtocol:
    """The standard protocol of a record set's dataset: KITTI's for "kitti-raw", else NYU's."""
    return KITTI_PROTOCOL if dataset == "kitti-raw" else NYU_PROTOCOL


def image_metrics(pred_m: np.ndarray, gt_m: np.ndarray, protocol: EvalProtocol = NYU_PROTOCOL,
                  valid: np.ndarray | None = None) -> dict[str, float] | None:
    """The six metrics of one image (see the module doc), or None if no pixel is valid.

    pred_m, gt_m: (H, W) metres, the same size; gt 0 = missing. valid: extra (H, W) mask.
    """
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} differ in shape")
    m = (gt > protocol.min_depth_m) & (gt < protocol.max_depth_m) & protocol.mask(*gt.shape)
    if valid is not None:
        m &= np.asarray(valid, bool)
    if not m.any():
        return None
    d = np.clip(pred[m], protocol.min_depth_m, protocol.max_depth_m)
    g = gt[m]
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
