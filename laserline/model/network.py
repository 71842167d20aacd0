"""The "residual of residual" network (Liao et al., ICRA 2017) and its ablation switches.

Input RGB (+ reference depth as a 4th channel), a ResNet encoder, an up-convolution decoder
back to half the input resolution (skips from the encoder's stages), and a K-bin softmax head.
With the global identity skip the bins span the *residual* (ground truth - reference; the range
comes from the training records) and the prediction is the reference + the expected residual;
without it the bins span depth itself.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import NetConfig
from .resnet import resnet

__all__ = ["NetConfig", "LaserlineNet"]


class UpBlock(nn.Module):
    """x2 bilinear up-sampling, concatenation with the encoder skip, two 3x3 conv + BN + ReLU."""

    def __init__(self, in_ch: int, skip_ch: int, out_ch: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_ch + skip_ch, out_ch, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_ch, out_ch, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None, size) -> torch.Tensor:
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        if skip is not None:
            x = torch.cat([x, skip], dim=1)
        return self.conv(x)


class LaserlineNet(nn.Module):
    """forward(rgb (B,3,H,W) normalised, reference (B,1,H,W) metres) -> logits (B,K,H/2,W/2)."""

    def __init__(self, config: NetConfig = NetConfig()) -> None:
        super().__init__()
        if config.bins < 2 or not config.bin_min < config.bin_max:
            raise ValueError(f"bad bins: {config.bins} over [{config.bin_min}, {config.bin_max}]")
        self.config = config
        self.encoder = resnet(config.depth, 4 if config.use_reference else 3)
        c4, c8, c16, c32 = self.encoder.channels
        d = config.decoder_channels
        self.up16 = UpBlock(c32, c16, d[0])
        self.up8 = UpBlock(d[0], c8, d[1])
        self.up4 = UpBlock(d[1], c4, d[2])
        self.up2 = UpBlock(d[2], 0, d[3])
        self.head = nn.Conv2d(d[3], config.bins, 1)
        self.register_buffer("centres", torch.linspace(config.bin_min, config.bin_max, config.bins))

    def forward(self, rgb: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        x = torch.cat([rgb, reference], dim=1) if self.config.use_reference else rgb
        if self.config.use_reference and reference is None:
            raise ValueError("this network takes rgb + reference")
        f4, f8, f16, f32 = self.encoder(x)
        h, w = rgb.shape[-2:]
        y = self.up16(f32, f16, f16.shape[-2:])
        y = self.up8(y, f8, f8.shape[-2:])
        y = self.up4(y, f4, f4.shape[-2:])
        y = self.up2(y, None, ((h + 1) // 2, (w + 1) // 2))
        return self.head(y)

    def expected(self, logits: torch.Tensor) -> torch.Tensor:
        """(B,K,h,w) -> (B,1,h,w): the softmax-weighted bin centres (residual or depth, metres)."""
        return (logits.softmax(dim=1) * self.centres.view(1, -1, 1, 1)).sum(dim=1, keepdim=True)

    def depth(self, logits: torch.Tensor, reference_half: torch.Tensor | None) -> torch.Tensor:
        """The predicted depth at half resolution: reference + expected residual with the global
        skip, the expected depth without it."""
        e = self.expected(logits)
        if self.config.global_skip:
            if reference_half is None:
                raise ValueError("the global skip needs the reference at half resolution")
            return reference_half + e
        return e
