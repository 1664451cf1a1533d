"""The U-Net's convolutions as main ran them before im2col + matmul became the CPU default,
for the "before" rows of the benchmarks: F.unfold + matmul for layers with 512+ input
channels, torch's direct convolution for the rest (and always for the downsampling, skip
and output layers, which were plain nn.Conv1d then)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from affordflow.nn.unet1d import Conv1d

GEMM_MIN_CHANNELS = 512


class BeforeConv1d(nn.Conv1d):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.device.type != "cpu" or self.in_channels < GEMM_MIN_CHANNELS or x.ndim != 3
                or self.kernel_size[0] == 1 or self.stride != (1,)):
            return super().forward(x)
        batch, channels, length = x.shape
        kernel, (padding,) = self.kernel_size[0], self.padding
        columns = F.unfold(x.unsqueeze(2), (1, kernel), padding=(0, padding)).transpose(1, 2)
        weight = self.weight.reshape(self.out_channels, channels * kernel)
        y = F.linear(columns.reshape(batch * length, channels * kernel), weight, self.bias)
        return y.view(batch, length, self.out_channels).transpose(1, 2)


def use_before_convs(module: nn.Module) -> nn.Module:
    """Switch every unet1d.Conv1d in `module` to main's previous kernels, in place (same
    parameters: only the class changes)."""
    for child in module.modules():
        if type(child) is Conv1d:
            child.__class__ = BeforeConv1d
    return module


def use_plain_convs(module: nn.Module) -> nn.Module:
    """Switch every unet1d.Conv1d in `module` to plain nn.Conv1d, in place."""
    for child in module.modules():
        if type(child) in (Conv1d, BeforeConv1d):
            child.__class__ = nn.Conv1d
    return module
