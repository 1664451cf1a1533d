"""Image-guided upsampling: per-patch decoder features -> a heatmap at full image resolution.

The patch head (decoder.py) maps each query to its patch's pixels from the query alone, so the
map can only be as sharp and as right as the patch token: on the CPU backbone's 16-px patches
a table object is a fraction of a patch, and the frozen tokens do not say which object it is
(docs/affordance.md, the probe). Here each pixel's value is the dot product of two vectors:

    heatmap(x) = < f(x), q(x) >

f(x): C features of the image at pixel x from a shallow convolutional net (two scales; they
depend on the pixels at most 5 px from x: one small object at 128 px), text-blind; q(x): C numbers the
decoder says for the patch holding x (text-conditioned: the decoder's memory holds the
prompt/text tokens), bilinearly upsampled. The decoder chooses *what to look for* per patch,
the pixels say *where it is* (the mask-embedding head of MaskFormer / SAM, with high-resolution
features from the image itself, as HQ-SAM and UNETR take them from early layers). The query
projection starts at zero, so a new model starts from the patch head's map alone.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ChannelNorm(nn.LayerNorm):
    """LayerNorm over the channels of each pixel of a (B, C, H, W) map. Not GroupNorm or
    BatchNorm: their statistics over the whole image would make every pixel's features depend
    on every other pixel."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def _conv(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), ChannelNorm(c_out), nn.SiLU())


class ImageGuidedUpsampler(nn.Module):
    def __init__(self, decoder_width: int, channels: int = 32, fine_width: int = 16, coarse_width: int = 32):
        super().__init__()
        self.fine = _conv(3, fine_width)
        self.coarse = nn.Sequential(_conv(fine_width, coarse_width, stride=2), _conv(coarse_width, coarse_width))
        self.to_pixel_features = nn.Conv2d(fine_width + coarse_width, channels, 1)
        self.to_query = nn.Linear(decoder_width, channels)
        nn.init.zeros_(self.to_query.weight)
        nn.init.zeros_(self.to_query.bias)

    def pixel_features(self, pixels: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) normalised image -> (B, C, S, S)."""
        fine = self.fine(pixels)
        coarse = F.interpolate(self.coarse(fine), size=fine.shape[-2:], mode="bilinear", align_corners=False)
        return self.to_pixel_features(torch.cat([fine, coarse], dim=1))

    def forward(self, decoded: torch.Tensor, pixels: torch.Tensor, grid_size: int) -> torch.Tensor:
        """(B, N, W) decoder outputs of the N = grid^2 patches + (B, 3, S, S) image -> (B, S, S)."""
        batch, size = decoded.shape[0], pixels.shape[-1]
        query = self.to_query(decoded).transpose(1, 2).reshape(batch, -1, grid_size, grid_size)
        query = F.interpolate(query, size=(size, size), mode="bilinear", align_corners=False)
        return (self.pixel_features(pixels) * query).sum(dim=1)
