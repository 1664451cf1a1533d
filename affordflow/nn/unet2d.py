"""A small convolutional U-Net on images: (B, C_in, S, S) -> (B, C_out, S, S) at full resolution.

Used as the pixel-feature network of the image-guided decoder head (peft/upsample.py,
pixel_net='unet') and by the convolutional bound of benchmarks/affordance_cnn_bound.py. Four
stride-2 downsamplings by default (128 px -> 8x8, the CPU ViT's patch grid), two 3x3
convolutions + GroupNorm + SiLU per level, skip connections back up with bilinear upsampling.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

DEFAULT_WIDTHS = (16, 32, 64, 128, 192)


def conv_block(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.GroupNorm(8, c_out), nn.SiLU(),
        nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False), nn.GroupNorm(8, c_out), nn.SiLU(),
    )


class UNet2d(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, widths: tuple[int, ...] = DEFAULT_WIDTHS):
        super().__init__()
        if any(w % 8 for w in widths):
            raise ValueError(f"U-Net widths must be multiples of 8 (GroupNorm with 8 groups); got {widths}")
        self.down = nn.ModuleList([conv_block(in_channels, widths[0])])
        self.down.extend(conv_block(a, b, stride=2) for a, b in zip(widths[:-1], widths[1:]))
        self.up = nn.ModuleList(conv_block(b + a, a) for a, b in zip(widths[:-1], widths[1:]))
        self.head = nn.Conv2d(widths[0], out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for block in self.down:
            x = block(x)
            skips.append(x)
        skips.pop()
        for block in reversed(self.up):
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return self.head(x)
