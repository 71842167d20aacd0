"""L = L_c + alpha * L_r over valid pixels: cross-entropy on the ground truth's bin and L1 on the
expected value, both averaged over the valid pixels (the paper sums; the mean keeps alpha and
the learning rate independent of batch size and resolution)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["bin_index", "laserline_loss"]


def bin_index(target: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Index of the bin centre nearest each target value (clamped to the first and last bins)."""
    step = (centres[-1] - centres[0]) / (len(centres) - 1)
    return torch.round((target - centres[0]) / step).clamp(0, len(centres) - 1).long()


def laserline_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    centres: torch.Tensor,
    alpha: float = 1.0,
    classification: bool = True,
    regression: bool = True,
) -> dict[str, torch.Tensor]:
    """logits (B,K,h,w); target (B,1,h,w) in the bins' units (residual or depth, metres);
    valid (B,1,h,w) bool. Returns {"loss", "ce", "l1"} (ce / l1 zero when switched off)."""
    if not (classification or regression):
        raise ValueError("at least one of classification and regression must be on")
    v = valid[:, 0]
    n = v.sum().clamp(min=1)
    zero = logits.sum() * 0.0
    ce = zero
    if classification:
        ce_map = F.cross_entropy(logits, bin_index(target[:, 0], centres), reduction="none")
        ce = (ce_map * v).sum() / n
    l1 = zero
    if regression:
        expected = (logits.softmax(dim=1) * centres.view(1, -1, 1, 1)).sum(dim=1)
        l1 = ((expected - target[:, 0]).abs() * v).sum() / n
    return {"loss": ce + alpha * l1, "ce": ce, "l1": l1}
